"""Backends of the real-time loop: simulated twin, ISOBUS over CAN, replay; the loop and its settings.

Modules: ``backend`` (interface, SensorFrame), ``loop`` (fixed-rate loop), ``sim``, ``isobus`` (+ ``tractor_ecu``
simulator), ``replay``, ``convert`` (LVDT volts -> depth), ``settings`` (realtime preset).
"""
