"""Depth, draught and position sensors of the machine, simulated."""
