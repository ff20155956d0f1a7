"""Adaptive Luenberger observer and extended Kalman filter (core + lifecycle nodes)."""

from .base import ESTIMATE_NAMES, Observer, make_observer  # noqa: F401  (pure stdlib)
