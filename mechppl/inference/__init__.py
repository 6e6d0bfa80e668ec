"""Inference: the exact grid filter, the particle-filter bank, evidence."""

from mechppl.inference.base import BeliefFilter, entropy

__all__ = ["BeliefFilter", "entropy"]
