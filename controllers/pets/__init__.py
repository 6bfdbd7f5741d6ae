"""PETS: probabilistic-ensemble dynamics model + CEM model-predictive control (the paper's method)."""

from .controller import PETS

__all__ = ["PETS"]
