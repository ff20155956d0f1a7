"""Input-output linearization controller with fault-tolerant compensation (core + node)."""
