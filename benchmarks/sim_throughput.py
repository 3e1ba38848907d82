"""Closed-loop simulator throughput: plant steps per second, one pass and a batch of 100, beside the
same loop built with python-control's ``input_output_response``.

"Plant step" = one 1/300 s step of one field's machine (hitch + tractor), with both depth sensors
and the controller at 30 Hz in the loop. The python-control loop is the hitch (saturation and flow
limit, as a NonlinearIOSystem) in series with the linear tractor, a P controller on the true depth
(python-control has no wheel or ultrasonic sensor), driven by the same tyre inputs on the same time
grid; it therefore does less work per step than subsoil's loop.

Run: ``.venv/bin/python benchmarks/sim_throughput.py`` (about a minute).
"""

from __future__ import annotations

import time

import control
import numpy as np

from subsoil.commands._controllers import controller_from_arg
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.plant.tractor import COMBINED_INPUTS
from subsoil.sim.closed_loop import run_pass
from subsoil.sim.settings import load_sim_settings
from subsoil.sim.twin import Twin

SPEED, LENGTH = 0.5, 20.0  # m/s, m: 40 s of driving, 12 000 plant steps per field


def subsoil_rate(batch: int) -> tuple[float, float]:
    machine, field, settings = load_machine(), load_field("field-a"), load_sim_settings()
    ctrl, _ = controller_from_arg("p", machine, settings)
    t0 = time.perf_counter()
    res = run_pass(machine, field, ctrl, speed_m_s=SPEED, length_m=LENGTH, batch=batch, seed=1)
    elapsed = time.perf_counter() - t0
    steps = (len(res.t_s) - 1) * settings.steps_per_control * batch
    return steps / elapsed, elapsed


def python_control_rate() -> tuple[float, float]:
    machine, field, settings = load_machine(), load_field("field-a"), load_sim_settings()
    hp = machine.hitch
    kp = 106.8  # V/m: the P design of the reconstructed GT at zeta 0.5 (subsoil design --controller p)
    twin = Twin(machine, field, speed_m_s=SPEED, length_m=LENGTH, batch=1, seed=1)
    n = int(LENGTH / SPEED * settings.plant_rate)
    t = np.arange(n) / settings.plant_rate
    ex = [twin.field_inputs(k) for k in range(n)]
    w = np.array([[e["w1"][0], e["dw1"][0], e["w2"][0], e["dw2"][0]] for e in ex]).T
    soil = np.array([e["soil"][0] for e in ex])
    vmax = hp.max_tool_speed / hp.height_per_volt

    def drive_acc(du, x0, x1):
        v = np.clip(hp.v_nominal + du, hp.v_min, hp.v_max)
        acc = -hp.tau * x1 + hp.k0k * (v - (hp.v_nominal + x0))
        if (x1 >= vmax and acc > 0) or (x1 <= -vmax and acc < 0):
            acc = 0.0  # flow limit
        return acc

    # The hitch's acceleration feeds the tractor directly, so it is a static block of its own: inside
    # the hitch's output function python-control would see an algebraic loop through the controller.
    hitch = control.nlsys(lambda _t, x, u, _p: [x[1], drive_acc(u[0], x[0], x[1])],
                          lambda _t, x, u, _p: hp.height_per_volt * np.array([x[0], x[1]]),
                          inputs=["du"], outputs=["alpha", "dalpha"], states=2, name="hitch")
    accel = control.nlsys(None, lambda _t, _x, u, _p: [hp.height_per_volt * drive_acc(
        u[0], u[1] / hp.height_per_volt, u[2] / hp.height_per_volt)],
        inputs=["du", "alpha", "dalpha"], outputs=["ddalpha"], name="accel")
    tractor = machine.tractor_model().state_space()
    ctrl = control.ss([], [], [], [[kp, -kp]], inputs=["r", "y_tool"], outputs=["du"], name="p")
    loop = control.interconnect(
        [hitch, accel, tractor, ctrl], inplist=["w1", "dw1", "w2", "dw2", "r", "f_s", "s_tool"],
        outlist=["tractor.y_tool"],
        connections=[["p.y_tool", "tractor.y_tool"], ["tractor.alpha", "hitch.alpha"],
                     ["tractor.dalpha", "hitch.dalpha"], ["tractor.ddalpha", "accel.ddalpha"],
                     ["accel.du", "p.du"], ["accel.alpha", "hitch.alpha"], ["accel.dalpha", "hitch.dalpha"],
                     ["hitch.du", "p.du"]])
    u = np.vstack([w, soil - soil[0], np.zeros(n), np.zeros(n)])
    t0 = time.perf_counter()
    control.input_output_response(loop, t, u, solve_ivp_method="RK45", t_eval=t)
    elapsed = time.perf_counter() - t0
    return n / elapsed, elapsed


def main() -> None:
    one, t1 = subsoil_rate(1)
    many, t100 = subsoil_rate(100)
    pc, tpc = python_control_rate()
    print(f"subsoil, one pass:        {one:12.0f} plant steps/s  ({t1:.1f} s)")
    print(f"subsoil, batch of 100:    {many:12.0f} plant steps/s  ({t100:.1f} s)")
    print(f"python-control loop:      {pc:12.0f} plant steps/s  ({tpc:.1f} s)")
    print(f"ratio batch / python-control: {many / pc:.0f}x; one pass / python-control: {one / pc:.0f}x")
    print(f"target: batch >= 1e6 steps/s: {'met' if many >= 1e6 else 'NOT met'}; "
          f">= 100x python-control: {'met' if many >= 100 * pc else 'NOT met'}")


if __name__ == "__main__":
    main()
