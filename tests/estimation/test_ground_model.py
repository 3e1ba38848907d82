"""The estimator's ground model: the field's ISO 8608 spectrum by first-order shaping stages of the
slope, against the spectrum itself and against a long draw of the model; the random walk it replaced."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import welch

from subsoil.errors import ModelError
from subsoil.estimation.model import ground_shaping, tine_model
from subsoil.estimation.settings import load_estimation
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.plant.terrain import iso8608_psd


@pytest.mark.parametrize("name, speed", [("field-a", 0.5), ("field-b", 6 / 3.6)])
def test_shaped_ground_follows_the_field_spectrum(name, speed):
    surface = load_field(name).surface
    dx = speed / 30.0
    shape = ground_shaping(surface, speed, dx, load_estimation())
    lo, hi = shape.band
    assert lo == surface.n_min and hi == pytest.approx(min(surface.n_max, 0.5 / dx))
    n = np.geomspace(lo, 0.8 * hi, 50)
    miss_db = 10 * np.log10(shape.psd(n, dx) / iso8608_psd(n, surface))
    # four stages over three decades: within a fraction of a dB, 1.4 dB where field B nears the sampling's Nyquist
    assert np.sqrt(np.mean(miss_db**2)) < 1.0 and np.max(np.abs(miss_db)) < 1.5 and shape.misfit_db < 1.0
    # the random walk (exponent 2) matched at the hitch's band misses the field by many dB at the band's ends
    walk = ground_shaping(surface, speed, dx, dataclasses.replace(load_estimation(), ground_model="random_walk"))
    walk_db = 10 * np.log10(walk.psd(n, dx) / iso8608_psd(n, surface))
    assert np.max(np.abs(walk_db)) > 4.0


def test_a_draw_of_the_model_has_its_psd_and_increment_variance():
    surface = load_field("field-b").surface
    dx = 0.05
    shape = ground_shaping(surface, 1.5, dx, load_estimation())
    rng = np.random.default_rng(7)
    fields, n = 8, 2**15
    s = rng.standard_normal((fields, shape.poles.size)) * np.sqrt(shape.step_var / (1 - shape.poles**2))
    g = np.empty((fields, n))
    g_k = np.zeros(fields)
    for k in range(n):
        s = s * shape.poles + rng.standard_normal(s.shape) * np.sqrt(shape.step_var)
        g_k = shape.leak * g_k + s.sum(axis=1)
        g[:, k] = g_k
    f, p = welch(g, fs=1 / dx, nperseg=4096, axis=1)
    # octaves from 0.1 to 6.4 1/m (resolved by the segments, below Nyquist): the draw's mean PSD is the model's
    for lo in 0.1 * 2.0 ** np.arange(6):
        band = (f >= lo) & (f < 2 * lo)
        ratio = p.mean(axis=0)[band].mean() / shape.psd(f[band], dx).mean()
        assert abs(10 * np.log10(ratio)) < 0.5, (lo, ratio)
    for m in (1, 20, 200):
        got = np.var(g[:, m:] - g[:, :-m])
        assert got == pytest.approx(shape.increment_variance(np.array([m]))[0], rel=0.1)


def test_random_walk_is_the_one_stage_model_matched_at_one_frequency():
    surface = load_field("field-a").surface
    params = dataclasses.replace(load_estimation(), ground_model="random_walk")
    shape = ground_shaping(surface, 0.5, 0.5 / 30, params)
    n_ref = params.ground_match_frequency / 0.5
    q = 2 * math.pi**2 * float(iso8608_psd(n_ref, surface)) * n_ref**2
    np.testing.assert_allclose(shape.step_var, [q * 0.5 / 30], rtol=1e-12)
    assert shape.poles.tolist() == [0.0]
    # its model has no slope state, the shaped one one per fitted stage
    machine, field = load_machine(), load_field("field-a")
    common = dict(speed_m_s=0.5, fs=10.0, setpoint_m=0.15, sensors=("wheel",))
    walk = tine_model(machine, field, params=params, **common)
    shaped = tine_model(machine, field, params=load_estimation(), **common)
    stages = ground_shaping(surface, 0.5, 0.05, load_estimation()).poles.size
    assert [s for s in walk.labels if s.startswith("ground_slope")] == []
    assert [s for s in shaped.labels if s.startswith("ground_slope")] == [f"ground_slope{j}" for j in range(stages)]
    assert shaped.n == walk.n + stages


def test_a_band_above_the_sampling_is_one_clear_error():
    surface = dataclasses.replace(load_field("field-a").surface, n_min=20.0, n_max=40.0)
    with pytest.raises(ModelError, match="^the field's band 20-40 1/m lies above the model's Nyquist frequency 15 1/m$"):
        ground_shaping(surface, 1.0, 1 / 30, load_estimation())
