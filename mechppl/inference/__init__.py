"""Inference: every filter and the one run function.

The filters — the exact grid filter (:class:`GridFilter`, thesis ch. 3), the particle
bank (:class:`ParticleBank`, thesis ch. 5) and the exact quadrature filter over θ for the
simple types (:class:`QuadratureFilter`) — implement one interface
(:class:`BeliefFilter`); :func:`run_filter` runs any of them over a recorded sequence.
"""

from mechppl.inference.base import BeliefFilter, NoHypothesisExplainsData, entropy
from mechppl.inference.grid import GridFilter
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.run import FilterTrace, run_filter
from mechppl.inference.smc import ParticleBank

__all__ = [
    "BeliefFilter",
    "FilterTrace",
    "GridFilter",
    "NoHypothesisExplainsData",
    "ParticleBank",
    "QuadratureFilter",
    "entropy",
    "run_filter",
]
