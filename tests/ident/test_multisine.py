"""Multisine excitation: line sets, synthesis, Schroeder phases, crest-factor optimisation."""

import re

import numpy as np
import pytest

from subsoil.errors import SpecError
from subsoil.ident import multisine
from subsoil.ident.multisine import (
    _lp_objective, cache_dir, crest_factor, design_multisine, excitation_lines, schroeder_phases, synthesise,
)

FS = 30.0


def test_lines_cover_band_on_dft_grid():
    n = 4096
    df = FS / n
    k = excitation_lines(n, FS, 0.05, 1.1, "full")
    assert k[0] * df >= 0.05 and (k[0] - 1) * df < 0.05
    assert k[-1] * df <= 1.1 and (k[-1] + 1) * df > 1.1
    np.testing.assert_array_equal(np.diff(k), 1)


def test_odd_and_random_odd_lines():
    n = 4096
    odd = excitation_lines(n, FS, 0.05, 1.1, "odd")
    assert np.all(odd % 2 == 1)
    ro = excitation_lines(n, FS, 0.05, 1.1, "random-odd", group_size=3, rng=np.random.default_rng(3))
    assert set(ro) <= set(odd)
    # exactly one line left out of every complete group of three consecutive odd lines
    groups = odd[: odd.size // 3 * 3].reshape(-1, 3)
    for g in groups:
        assert np.isin(g, ro).sum() == 2, g
    assert odd.size - ro.size == groups.shape[0]


def test_synthesis_is_the_cosine_sum():
    n = 64
    lines = np.array([1, 3, 4, 7])
    amps = np.array([1.0, 0.5, 2.0, 0.3])
    ph = np.array([0.1, -1.0, 2.0, 3.0])
    t = np.arange(n)
    direct = sum(a * np.cos(2 * np.pi * k * t / n + p) for k, a, p in zip(lines, amps, ph))
    np.testing.assert_allclose(synthesise(lines, amps, ph, n), direct, atol=1e-12)


def test_schroeder_closed_form_for_flat_spectrum():
    F = 25
    i = np.arange(1, F + 1)
    expected = np.mod(-np.pi * i * (i - 1) / F, 2 * np.pi)
    got = schroeder_phases(np.ones(F))
    np.testing.assert_allclose(np.exp(1j * got), np.exp(1j * expected), atol=1e-12)


def test_lp_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    n, lines = 256, np.arange(3, 20)
    amps = rng.uniform(0.5, 1.5, lines.size)
    ph = rng.uniform(0, 2 * np.pi, lines.size)
    f, g = _lp_objective(ph, lines, amps, n, 16)
    h = 1e-6
    fd = np.array([(_lp_objective(ph + h * e, lines, amps, n, 16)[0] - _lp_objective(ph - h * e, lines, amps, n, 16)[0])
                   / (2 * h) for e in np.eye(lines.size)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("kind,n", [("full", 2048), ("odd", 4096), ("random-odd", 4096)])
def test_optimised_crest_factor_acceptance(kind, n):
    # the experiment design's targets: >= 30 lines over 0.05-1.1 Hz, crest factor <= 1.5, better than Schroeder on the same lines
    ms = design_multisine(FS, n, 0.05, 1.1, kind=kind, phases="optimised", cache=False)  # the optimiser itself
    assert ms.lines.size >= 30
    assert ms.crest_factor <= 1.5, ms.crest_factor
    schroeder = crest_factor(synthesise(ms.lines, ms.amplitudes, schroeder_phases(ms.amplitudes), n))
    assert ms.crest_factor < schroeder - 0.2, (ms.crest_factor, schroeder)


def test_signal_scaling_and_spectrum():
    ms = design_multisine(FS, 512, 0.05, 1.1, kind="odd", phases="schroeder")
    v = ms.signal(1.5, 5.0, periods=3)
    assert v.size == 3 * 512
    assert np.max(np.abs(v - 5.0)) == pytest.approx(1.5, rel=1e-12)
    np.testing.assert_allclose(v[:512], v[512:1024])
    spec = np.abs(np.fft.rfft(v[:512] - 5.0))
    off = np.setdiff1d(np.arange(spec.size), ms.lines)
    assert np.max(spec[off]) < 1e-10 * np.max(spec)
    # flat amplitude spectrum
    np.testing.assert_allclose(spec[ms.lines], spec[ms.lines][0], rtol=1e-10)


@pytest.mark.parametrize("args,msg", [
    (dict(kind="even"), "multisine kind must be one of full, odd, random-odd, got 'even'"),
    (dict(f_max=16.0), "f_max 16 Hz must stay below the Nyquist frequency 15 Hz"),
    (dict(f_min=2.0, f_max=1.0), "multisine band needs 0 < f_min < f_max, got 2 and 1 Hz"),
    (dict(phases="magic"), "multisine phases must be one of schroeder, random, optimised, got 'magic'"),
])
def test_bad_specs(args, msg):
    kw = dict(f_min=0.05, f_max=1.1)
    kw.update(args)
    with pytest.raises(SpecError, match="^" + re.escape(msg) + "$"):
        design_multisine(FS, 512, kw.pop("f_min"), kw.pop("f_max"), **kw)


# --- the disk cache of optimised phases ---------------------------------------------------------------
CACHED = dict(fs=FS, n_samples=256, f_min=0.3, f_max=3.0, kind="random-odd", seed=5)


def _design(**kw):
    a = dict(CACHED)
    a.update(kw)
    return design_multisine(a.pop("fs"), a.pop("n_samples"), a.pop("f_min"), a.pop("f_max"), **a)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    return tmp_path / "subsoil" / "multisine"


def _no_optimiser(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("the optimiser ran on a cache hit")
    monkeypatch.setattr(multisine, "optimise_phases", refuse)


def test_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c" / "subsoil" / "multisine"
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "subsoil" / "multisine"


def test_cache_hit_returns_the_identical_signal(cache, monkeypatch):
    fresh = _design(cache=False)
    first = _design()
    files = list(cache.glob("*.npz"))
    assert len(files) == 1
    _no_optimiser(monkeypatch)
    hit = _design()
    assert np.array_equal(hit.phases, fresh.phases) and np.array_equal(hit.lines, fresh.lines)
    assert np.array_equal(hit.signal(1.0, 5.0, 2), first.signal(1.0, 5.0, 2))
    # another design is another file, not the cached one
    monkeypatch.undo()
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache.parent.parent))
    other = _design(seed=6)
    assert len(list(cache.glob("*.npz"))) == 2
    assert not np.array_equal(other.phases[: min(other.lines.size, hit.lines.size)],
                              hit.phases[: min(other.lines.size, hit.lines.size)])


@pytest.mark.parametrize("damage", ["garbage", "truncated", "phases changed", "other key"])
def test_damaged_cache_file_is_recomputed(cache, damage):
    fresh = _design(cache=False)
    _design()
    path, = cache.glob("*.npz")
    if damage == "garbage":
        path.write_bytes(b"not an npz at all\n")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    else:
        with np.load(path) as f:
            parts = {k: f[k] for k in f.files}
        if damage == "phases changed":
            parts["phases"] = parts["phases"] + 1e-3  # the stored checksum no longer matches
        else:
            parts["key"] = np.array(str(parts["key"]).replace('"seed": 5', '"seed": 7'))
        with path.open("wb") as out:
            np.savez(out, **parts)
    again = _design()
    assert np.array_equal(again.phases, fresh.phases)
    with np.load(path) as f:  # and the file was replaced by a good one
        assert np.array_equal(f["phases"], fresh.phases)


def test_unwritable_cache_still_designs(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would go")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    assert np.array_equal(_design().phases, _design(cache=False).phases)
