"""Inference: every filter and the one run function.

The filters — the exact grid filter (:class:`GridFilter`, thesis ch. 3), the particle
bank (:class:`ParticleBank`, thesis ch. 5) and the exact quadrature filter over θ for the
simple types (:class:`QuadratureFilter`) — implement one interface
(:class:`BeliefFilter`); :func:`run_filter` runs any of them over a recorded sequence.
:class:`NoiseMarginal` (built by :func:`learned_noise`) marginalises any of them exactly
over a grid of noise levels — noise learned from the data — and is a ``BeliefFilter`` too.
Each is built from one description, :func:`build_filter` of a :class:`FilterSpec`
(:mod:`mechppl.inference.spec`; :func:`register_filter` adds a kind).
"""

from mechppl.inference.base import BeliefFilter, NoHypothesisExplainsData, entropy
from mechppl.inference.grid import GridFilter
from mechppl.inference.noise_marginal import NoiseMarginal, learned_noise
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.run import FilterTrace, run_filter
from mechppl.inference.smc import ParticleBank
from mechppl.inference.spec import FilterSpec, build_filter, register_filter, spec_of

__all__ = [
    "BeliefFilter",
    "FilterSpec",
    "FilterTrace",
    "GridFilter",
    "NoHypothesisExplainsData",
    "NoiseMarginal",
    "ParticleBank",
    "QuadratureFilter",
    "build_filter",
    "entropy",
    "learned_noise",
    "register_filter",
    "run_filter",
    "spec_of",
]
