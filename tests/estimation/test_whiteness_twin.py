"""The estimator's wheel innovations on the twin are white (Ljung-Box at 1 %, 20 lags) with the shipped
model, and coloured on the same readings with the earlier one (the ``earlier`` estimation preset: two
Gauss-Markov lags for the wheel's error, the rear tyre on a track of its own, no ruts in the tracks, the
soil force a random walk)."""

import numpy as np

from subsoil.controllers.factory import from_json
from subsoil.controllers.lqg import OnEstimate
from subsoil.design.for_machine import design_for_machine
from subsoil.estimation.kalman import TineEstimator
from subsoil.estimation.model import tine_model
from subsoil.estimation.sensors import TwinSensors
from subsoil.estimation.settings import load_estimation
from subsoil.estimation.whiteness import ljung_box
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sim.rng import generator
from subsoil.sim.settings import load_sim_settings
from subsoil.sim.trials import run_trial


class _Recorded:
    """The twin's sensors, every sample's readings kept for a replay through another filter."""

    def __init__(self, source):
        self.source, self.samples = source, []

    def reset(self):
        self.source.reset()
        self.samples = []

    def __call__(self, r):
        out = self.source(r)
        self.samples.append({k: np.array(v, float) for k, v in out.items()})
        return out


def _replay(model, samples, commands, batch):
    est = TineEstimator(model, batch)
    for readings, u in zip(samples, commands):
        est.update(readings)
        est.predict(u)
    return est.normalised_innovations("wheel")


def test_wheel_innovations_are_white_on_the_twin_and_were_not_with_the_earlier_model():
    # field B at its trial speed, PIDF on the estimate (no Riccati design), 3 fields of 40 m
    machine, settings, field = load_machine(), load_sim_settings(), load_field("field-b")
    speed, runs, length, seed = 6 / 3.6, 3, 40.0, 20261225
    shipped = load_estimation(field="field-b")
    earlier = load_estimation("earlier", field="field-b")
    common = dict(speed_m_s=speed, fs=settings.control_rate, setpoint_m=settings.setpoint_depth,
                  sensors=shipped.inputs, computation_delay=settings.computation_delay)
    model = tine_model(machine, field, params=shipped, **common)
    loop = OnEstimate(from_json(design_for_machine("pidf", machine, settings)), model)
    n = int(np.floor((length + 5.0 * speed) / speed * settings.control_rate)) + 1
    loop.source = _Recorded(TwinSensors(machine, shipped, model.sensors, batch=runs, n_samples=4 * n,
                                        dt_s=1.0 / settings.control_rate, rng=generator("estimator sensors", seed)))
    res = run_trial(machine, field, loop, speed_m_s=speed, length_m=length, runs=runs, seed=seed,
                    settings=settings, estimation=shipped)
    k0 = int(settings.settle_time * res.passes.fs)
    nu = loop.estimator.normalised_innovations("wheel")
    samples, commands = loop.source.samples, res.passes.command_v.T
    # the replay is the loop's own filter, number for number
    np.testing.assert_array_equal(_replay(model, samples, commands, runs), nu)
    p_shipped = [ljung_box(nu[k0:, i], 20)[1] for i in range(runs)]
    assert min(p_shipped) > 0.01, p_shipped
    nu_earlier = _replay(tine_model(machine, field, params=earlier, **common), samples, commands, runs)
    p_earlier = [ljung_box(nu_earlier[k0:, i], 20)[1] for i in range(runs)]
    assert max(p_earlier) < 0.01, p_earlier
