"""Induction-motor alpha-beta plant and current-sensor fault injector (core + nodes)."""
