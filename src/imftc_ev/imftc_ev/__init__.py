"""Electric-vehicle longitudinal dynamics and driver speed reference (core + node)."""
