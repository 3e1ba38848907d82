"""Several controllers side by side in one batch, each on its own slice of the fields.

Comparing controllers on the *same* random fields (paired comparison) removes the field-to-field
spread from their differences, and one batch of all of them costs about what one costs alone.
"""

from __future__ import annotations

import numpy as np

from ..controllers.base import Controller

__all__ = ["ControllerBank"]


class ControllerBank:
    """Controllers ``[c_0, c_1, ...]`` (None: hold ``v_nominal``), each driving ``runs`` fields."""

    def __init__(self, controllers: list[Controller | None], runs: int, v_nominal: float, fs: float):
        self.controllers = list(controllers)
        self.runs = int(runs)
        self.v_nominal = float(v_nominal)
        self.fs = float(fs)

    def slice(self, i: int) -> slice:
        return slice(i * self.runs, (i + 1) * self.runs)

    def reset(self) -> None:
        for c in self.controllers:
            if c is not None:
                c.reset()

    def step(self, measurement: np.ndarray, setpoint, dt: float) -> np.ndarray:
        out = np.empty(len(self.controllers) * self.runs)
        for i, c in enumerate(self.controllers):
            s = self.slice(i)
            out[s] = self.v_nominal if c is None else np.asarray(c.step(measurement[s], setpoint, dt), float)
        return out
