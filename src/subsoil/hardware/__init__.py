"""Backends of the real-time loop: simulated twin, ISOBUS over CAN, replay."""
