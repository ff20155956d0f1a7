"""Adaptive Luenberger observer and extended Kalman filter (core + lifecycle nodes)."""
