"""The estimator's ground model: the field's ISO 8608 spectrum by first-order shaping stages of the
slope, against the spectrum itself and against a long draw of the model; the tyres' inputs, the line's
ground through the tracks' coherence and the contact patch plus their own part; the random walk it
replaced."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import welch

from subsoil.errors import ModelError
from subsoil.estimation.model import ground_shaping, tine_model, track_shaping, tyre_kernel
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
    # its model has no slope state, the shaped one one per fitted stage of the ground and of each track
    machine, field = load_machine(), load_field("field-a")
    common = dict(speed_m_s=0.5, fs=10.0, setpoint_m=0.15, sensors=("wheel",))
    walk = tine_model(machine, field, params=params, **common)
    shaped = tine_model(machine, field, params=load_estimation(), **common)
    stages = ground_shaping(surface, 0.5, 0.05, load_estimation()).poles.size
    assert [s for s in walk.labels if "slope" in s] == []
    assert [s for s in shaped.labels if s.startswith("ground_slope")] == [f"ground_slope{j}" for j in range(stages)]
    # the tracks' own parts: the front's shaped (with the field's ruts), the rear's the same a wheelbase
    # later, the chain reaching the rear kernel's far end
    front = track_shaping(surface, machine.tyres.contact_length_front, 0.05, load_estimation(), field.ruts)
    assert [s for s in shaped.labels if s.startswith("track")] == [f"track1_slope{j}" for j in range(front.poles.size)]
    chain = round(machine.tractor.wheelbase / 0.05) + round(machine.tyres.contact_length_rear / 0.05)
    assert [s for s in shaped.labels if s.startswith("rear_track")] == [f"rear_track{i + 1}" for i in range(chain - 1)]
    own = tine_model(machine, field, params=dataclasses.replace(load_estimation(), rear_tyre_track="own"), **common)
    tracks = [track_shaping(surface, c, 0.05, load_estimation(), field.ruts).poles.size
              for c in (machine.tyres.contact_length_front, machine.tyres.contact_length_rear)]
    assert [s for s in own.labels if s.startswith("track")] == [f"track{i + 1}_slope{j}" for i in range(2)
                                                                 for j in range(tracks[i])]
    # the line reaches the front tyre's kernel beyond its axle
    reach = tyre_kernel(surface, machine.tyres.contact_length_front, 0.05, load_estimation()).size // 2
    assert shaped.ground.stop - shaped.ground.start == walk.ground.stop - walk.ground.start + reach
    np.testing.assert_array_equal(tyre_kernel(surface, 0.3, 0.05, params), [1.0])


@pytest.mark.parametrize("name, speed", [("field-a", 0.5), ("field-b", 6 / 3.6)])
def test_a_tyre_reads_the_enveloped_track_coherent_with_the_line(name, speed):
    """The tyre's input, kernel over the line plus its own part: its PSD is the enveloped track's,
    ``Gd sinc^2(n L)``, and its coherent part the field's tyre coherence through the patch."""
    surface, params, dx, contact = load_field(name).surface, load_estimation(), speed / 30, 0.45
    kernel = tyre_kernel(surface, contact, dx, params)
    np.testing.assert_allclose(kernel, kernel[::-1], atol=1e-15)  # zero phase: no shift of the track
    # truncated to +-1 m, the Cauchy kernel of exp(-n / n_c) keeps 0.72 of the long waves' 0.9
    assert 0.65 < kernel.sum() < surface.tyre_coherence
    m = np.arange(kernel.size) - kernel.size // 2
    n = np.geomspace(0.1, 0.75 / contact, 40)
    response = np.cos(2 * np.pi * np.outer(n, m) * dx) @ kernel
    coherent = surface.tyre_coherence * np.exp(-n / surface.tyre_coherence_cutoff) * np.sinc(n * contact)
    np.testing.assert_allclose(response, coherent, atol=0.07)
    ground, own = ground_shaping(surface, speed, dx, params), track_shaping(surface, contact, dx, params)
    n = np.geomspace(surface.n_min, 0.6 / contact, 40)
    response = np.cos(2 * np.pi * np.outer(n, m) * dx) @ kernel
    tyre = response**2 * ground.psd(n, dx) + own.psd(n, dx)
    miss_db = 10 * np.log10(tyre / (iso8608_psd(n, surface) * np.sinc(n * contact) ** 2))
    # the own part rises with 1 - c(n)^2 around n_c, which the stages follow to within 3 dB
    assert np.max(np.abs(miss_db)) < 3.5 and np.sqrt(np.mean(miss_db**2)) < 1.5, np.round(miss_db, 2)


def test_a_band_above_the_sampling_is_one_clear_error():
    surface = dataclasses.replace(load_field("field-a").surface, n_min=20.0, n_max=40.0)
    with pytest.raises(ModelError, match="^the field's band 20-40 1/m lies above the model's Nyquist frequency 15 1/m$"):
        ground_shaping(surface, 1.0, 1 / 30, load_estimation())


def test_the_field_spectrum_makes_the_intervals_more_honest_on_the_twin():
    """Field A on the twin, PIDF on the estimate (no Riccati design: the estimator alone sets the
    intervals), 4 fields of 30 m: the 95 % intervals hold 96 % of the true depths with the field's
    spectrum, 87 % with the random walk (the rest of the shipped model the same)."""
    from subsoil.controllers.factory import from_json
    from subsoil.controllers.lqg import OnEstimate
    from subsoil.design.for_machine import design_for_machine
    from subsoil.sim.settings import load_sim_settings
    from subsoil.sim.trials import run_trial

    machine, settings, field = load_machine(), load_sim_settings(), load_field("field-a")
    cover = {}
    for ground in ("spectrum", "random_walk"):
        est = dataclasses.replace(load_estimation(field="field-a"), ground_model=ground)
        model = tine_model(machine, field, speed_m_s=0.5, fs=settings.control_rate, setpoint_m=settings.setpoint_depth,
                           params=est, sensors=est.inputs, computation_delay=settings.computation_delay)
        loop = OnEstimate(from_json(design_for_machine("pidf", machine, settings)), model)
        res = run_trial(machine, field, loop, speed_m_s=0.5, length_m=30.0, runs=4, seed=31, settings=settings,
                        estimation=est)
        k0 = int(settings.settle_time * res.passes.fs)
        err = res.estimate_m[:, k0:] - res.passes.depth_true_m[:, k0:]
        err -= err.mean(axis=1, keepdims=True)  # the sinkage offset apart
        cover[ground] = float(np.mean(np.abs(err) <= 1.96 * res.estimate_sd_m[None, k0:]))
    assert cover["spectrum"] > 0.89 and cover["spectrum"] > cover["random_walk"] + 0.03, cover
