"""Several controllers in one batch give what each gives alone, on the same fields."""

import numpy as np

from subsoil.commands._controllers import controller_from_arg
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sim.settings import load_sim_settings
from subsoil.sim.trials import run_trial, run_trials


def test_bank_equals_separate_runs_and_shares_fields():
    machine, field, settings = load_machine(), load_field("field-b"), load_sim_settings()
    p, _ = controller_from_arg("p", machine, settings)
    together = run_trials(machine, field, {"none": None, "p": p}, speed_m_s=1.6, length_m=12.0, runs=2, seed=9)
    alone = run_trial(machine, field, p, speed_m_s=1.6, length_m=12.0, runs=2, seed=9)
    np.testing.assert_array_equal(together["p"].passes.depth_measured_m, alone.passes.depth_measured_m)
    np.testing.assert_array_equal(together["p"].true.range_m, alone.true.range_m)
    # the same fields under both: identical surface under the tine, different depth
    np.testing.assert_array_equal(together["none"].passes.surface_m, together["p"].passes.surface_m)
    assert np.all(together["p"].true.std_m < together["none"].true.std_m)
