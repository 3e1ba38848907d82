"""Random field surfaces: ISO 8608 profiles of the tine line and the tyre tracks, clods, stubble, ruts.

:func:`realise_field` draws ``batch`` independent fields from a :class:`~subsoil.plant.field.FieldParams`
on one uniform grid and returns a :class:`FieldSurface` whose layers the simulator samples.

Lines on the field. The tine, the pendulum wheel and the ultrasonic sensor run on one line (the *tine
line*; the wheel runs close beside the tine). The tractor tyres run on the *tyre tracks*, about 0.9 m to
each side; their profile is partially correlated with the tine line (see :func:`synthesise_profiles`).
Clods and stubble lie on top of the soil of the tine line; ruts are in the tyre tracks only; steps
(plateaus) run across the whole working width.

Heights are in metres, up; ``x`` is distance along the pass (m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import fft, ndimage, special

from ..errors import ModelError
from ..threads import cpus, on_threads, row_blocks
from .field import ClodParams, ContactParams, FieldParams, RutParams, StepParams, StubbleParams, SurfaceParams

__all__ = [
    "FieldSurface",
    "realise_field",
    "realise_fields",
    "iso8608_psd",
    "synthesise_profiles",
    "LAYERS",
]

#: Names of the (batch, n) layers of a :class:`FieldSurface`.
LAYERS = ("soil", "tyre", "clods", "stubble", "sinkage")

#: Fields synthesised at once (bounds the spectra's temporaries to a few MiB).
_SYNTH_BLOCK = 32
#: Fields a thread draws at least when a batch is drawn on several (fewer do not repay starting one).
_FIELDS_PER_THREAD = 64

#: Gamma shape of residue patch thickness (coefficient of variation 1/sqrt(4) = 0.5); a modelling choice.
_RESIDUE_THICKNESS_SHAPE = 4.0


class _OneStream:
    """Draws for ``batch`` fields from one generator (:func:`realise_field`): row-shaped draws are one
    call of shape (batch, ...), ragged ones (a count per field) one call of the total."""

    def __init__(self, rng: np.random.Generator, batch: int):
        self.rng, self.batch = rng, batch

    def rows(self, name: str, *args, shape: tuple = ()) -> np.ndarray:
        return getattr(self.rng, name)(*args, size=(self.batch, *shape))

    def ragged(self, name: str, counts: np.ndarray, *args) -> np.ndarray:
        return getattr(self.rng, name)(*args, size=int(np.sum(counts)))

    def per_row(self, draw) -> list:
        return [draw(self.rng) for _ in range(self.batch)]


class _FieldStreams:
    """Draws for one field per generator (:func:`realise_fields`): field i's numbers come from
    ``generators[i]`` in the order :func:`realise_field` draws them for one field, so a batch holds
    exactly the fields drawn one by one."""

    def __init__(self, generators: list[np.random.Generator]):
        self.gens, self.batch = list(generators), len(generators)

    def rows(self, name: str, *args, shape: tuple = ()) -> np.ndarray:
        return np.concatenate([getattr(g, name)(*args, size=(1, *shape)) for g in self.gens])

    def ragged(self, name: str, counts: np.ndarray, *args) -> np.ndarray:
        parts = [getattr(g, name)(*args, size=int(c)) for g, c in zip(self.gens, counts)]
        return np.concatenate(parts) if parts else np.empty(0)

    def per_row(self, draw) -> list:
        return [draw(g) for g in self.gens]


def _per_field(rows: np.ndarray, batch: int) -> np.ndarray:
    """How many of the features ``rows`` (field index of each) lie in each field."""
    return np.bincount(rows, minlength=batch)


def iso8608_psd(n: np.ndarray, surface: SurfaceParams) -> np.ndarray:
    """One-sided displacement PSD ``Gd(n) = Gd(n0) (n/n0)^-w`` (m^3) at spatial frequency ``n`` (1/m)."""
    n = np.asarray(n, dtype=float)
    return surface.gd_n0 * (n / surface.n0) ** (-surface.waviness)


def _band_power(n_k: np.ndarray, dn: float, surface: SurfaceParams) -> np.ndarray:
    """Integral of ``Gd`` over each line's cell ``[n_k - dn/2, n_k + dn/2]`` intersected with the band (m^2).

    ``int_a^b Gd0 (n/n0)^-w dn = Gd0 n0^w (b^(1-w) - a^(1-w)) / (1-w)``, or ``Gd0 n0 ln(b/a)`` at w = 1.
    """
    lo = np.clip(n_k - 0.5 * dn, surface.n_min, surface.n_max)
    hi = np.clip(n_k + 0.5 * dn, surface.n_min, surface.n_max)
    w = surface.waviness
    scale = surface.gd_n0 * surface.n0**w
    out = np.zeros_like(n_k)
    ok = hi > lo
    if abs(w - 1.0) < 1e-12:
        out[ok] = scale * np.log(hi[ok] / lo[ok])
    else:
        out[ok] = scale * (hi[ok] ** (1.0 - w) - lo[ok] ** (1.0 - w)) / (1.0 - w)
    return out


def _profile_length(n_points: int, dx: float, n_min: float) -> int:
    # The synthesis is periodic over N dx; make that at least two of the longest wavelengths so the
    # band's low edge is resolved by a few spectral lines, then cut the first n_points.
    want = max(n_points, math.ceil(2.0 / (n_min * dx)))
    return fft.next_fast_len(want, real=True)


def synthesise_profiles(
    surface: SurfaceParams, n_points: int, dx: float, *, batch: int, rng: np.random.Generator,
    workers: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Tine-line and tyre-track profiles, each (batch, n_points), by the spectral method (one FFT each).

    Convention: ``Gd`` is one-sided (ISO 8608), so ``var z = integral_0^inf Gd(n) dn``. On N points at
    spacing dx the lines are ``n_k = k / (N dx)``, ``dn = 1/(N dx)``; the profile is the sum of cosines
    ``z(x) = sum_k A_k cos(2 pi n_k x + phi_k)`` with ``A_k = sqrt(2 Gd(n_k) dn)`` (each cosine carries
    variance ``A_k^2/2 = Gd dn``) and independent uniform phases, for ``n_min <= n_k <= n_max``.
    ``irfft`` of ``X_k = (N/2) A_k e^{i phi_k}`` returns exactly that sum.

    Each line carries the exact integral of ``Gd`` over its cell ``[n_k - dn/2, n_k + dn/2]`` clipped to
    the band (``Gd(n_k) dn`` to first order), so the profile variance is the band integral of ``Gd``
    even for steep spectra whose lowest lines are coarse.

    Tyre tracks: ``X_tyre = c(n) X_tine + sqrt(1 - c(n)^2) X_indep`` with ``X_indep`` an independent
    realisation of the same spectrum and ``c(n) = tyre_coherence exp(-n / tyre_coherence_cutoff)``:
    long waves are common to both lines, short ones are not (their ordinary coherence is ``c(n)^2``).
    Both lines have the same PSD ``Gd``.
    """
    n_syn = _profile_length(n_points, dx, surface.n_min)
    n_k = fft.rfftfreq(n_syn, d=dx)
    amp = np.sqrt(2.0 * _band_power(n_k, 1.0 / (n_syn * dx), surface))
    # Only the lines whose cell meets the band carry power (those of n_min <= n <= n_max, a fifth of
    # them for a band to 10 1/m on a 1 cm grid): the others' phases are drawn (the streams stay those
    # of every line) but their coefficients are zero, so the cosines and sines are taken in the band only.
    lit = np.flatnonzero(amp)
    band = slice(int(lit[0]), int(lit[-1]) + 1) if lit.size else slice(0, 0)
    scale = 0.5 * n_syn * amp[band]
    src = rng if isinstance(rng, (_OneStream, _FieldStreams)) else _OneStream(rng, batch)
    c = surface.tyre_coherence * np.exp(-n_k[band] / surface.tyre_coherence_cutoff)
    own = np.sqrt(1.0 - c**2)
    tine = np.empty((batch, n_points))
    tyre = np.empty((batch, n_points))
    if isinstance(src, _OneStream):  # one stream: all tine phases, then all own ones
        phase_tine = src.rows("uniform", 0.0, 2.0 * np.pi, shape=(n_k.size,))[:, band]
        phase_own = src.rows("uniform", 0.0, 2.0 * np.pi, shape=(n_k.size,))[:, band]
    # a block of fields at a time keeps the spectra's temporaries small (the rows are independent)
    raw = np.empty((min(batch, _SYNTH_BLOCK), 2, n_k.size))
    # the inverse FFTs' threads: all CPUs for a large batch by default (a few fields' transforms do not
    # repay a second worker); each field's transform is its own, so the numbers do not depend on them
    if workers is None:
        workers = cpus() if batch >= _FIELDS_PER_THREAD else 1
    # the spectra, their lines outside the band zero for every block
    spectra = np.zeros((2, min(batch, _SYNTH_BLOCK), n_k.size), complex)
    for r0 in range(0, batch, _SYNTH_BLOCK):
        rows = slice(r0, min(batch, r0 + _SYNTH_BLOCK))
        m = rows.stop - rows.start
        if isinstance(src, _FieldStreams):  # per field: its tine phases, then its own
            # uniform(0, 2 pi) is 0 + 2 pi * random() (numpy's formula), so drawing random() in place and
            # scaling gives its numbers without a temporary per field
            for i, g in enumerate(src.gens[rows]):
                g.random(out=raw[i].reshape(-1))
            phases = np.multiply(raw[:m, :, band], 2.0 * np.pi)
            p_tine, p_own = phases[:, 0], phases[:, 1]
        else:
            p_tine, p_own = phase_tine[rows], phase_own[rows]
        # scale e^{i phi} and the tyre mix by real and imaginary parts: the same numbers as the
        # complex products of real factors, without their complex arithmetic
        x_tine, x_tyre = spectra[0][:m], spectra[1][:m]
        for part, fn in (("real", np.cos), ("imag", np.sin)):
            tine_part = scale * fn(p_tine)
            setattr(x_tine[:, band], part, tine_part)
            setattr(x_tyre[:, band], part, c * tine_part + own * (scale * fn(p_own)))
        tine[rows] = fft.irfft(x_tine, n=n_syn, axis=1, workers=workers)[:, :n_points]
        tyre[rows] = fft.irfft(x_tyre, n=n_syn, axis=1, workers=workers)[:, :n_points]
    return tine, tyre


def _poisson_positions(rate_per_m: float, x0: float, x1: float, batch: int, src):
    """Row index and position of a Poisson point process of ``rate_per_m`` on [x0, x1] in each row,
    and the count per row."""
    counts = src.rows("poisson", rate_per_m * (x1 - x0))
    rows = np.repeat(np.arange(batch), counts)
    return rows, src.ragged("uniform", counts, x0, x1), counts


def _paint_max(layer: np.ndarray, rows, centres, half_widths, heights, shape, x0: float, dx: float) -> None:
    """``layer[row] = max(layer[row], height * shape(u / half_width))`` over ``|u| <= half_width``.

    ``shape`` maps the normalised offset in [-1, 1] to [0, 1]. Vectorised over the features; one pass
    per grid offset. The feature is at least one sample wide so narrow stalks are never lost.
    """
    if rows.size == 0:
        return
    n = layer.shape[1]
    reach = int(math.ceil(float(np.max(half_widths)) / dx)) + 1
    i_centre = np.rint((centres - x0) / dx).astype(np.intp)
    for j in range(-reach, reach + 1):
        idx = i_centre + j
        u = (x0 + idx * dx - centres) / np.maximum(half_widths, 0.5 * dx)
        keep = (idx >= 0) & (idx < n) & (np.abs(u) <= 1.0)
        if j == 0:
            keep |= (idx >= 0) & (idx < n)  # nearest sample always carries the feature
            u = np.where(np.abs(u) <= 1.0, u, 0.0)
        if np.any(keep):
            np.maximum.at(layer, (rows[keep], idx[keep]), heights[keep] * shape(u[keep]))


def _clods(p: ClodParams, x: np.ndarray, batch: int, src) -> np.ndarray:
    """Loose clods: Poisson centres, log-normal heights truncated at ``height_max``, log-normal
    length/height ratios, half-ellipse shape."""
    layer = np.zeros((batch, x.size))
    if p.density == 0.0:
        return layer
    dx = x[1] - x[0]
    rows, centres, counts = _poisson_positions(p.density, x[0], x[-1], batch, src)
    # Truncated log-normal by inversion: ln h = ln median + ln(gsd) Z with Z <= z_max.
    sigma = math.log(p.height_gsd)
    if sigma > 0:
        z_max = math.log(p.height_max / p.height_median) / sigma
        u = src.ragged("uniform", counts, 0.0, special.ndtr(z_max))
        heights = p.height_median * np.exp(sigma * special.ndtri(u))
    else:
        heights = np.full(rows.size, min(p.height_median, p.height_max))
    # length = height x a log-normal aspect ratio (median length_per_height), drawn independently
    aspect = p.length_per_height * np.exp(math.log(p.length_gsd) * src.ragged("standard_normal", counts))
    half = 0.5 * aspect * heights
    _paint_max(layer, rows, centres, half, heights, lambda u: np.sqrt(np.clip(1.0 - u * u, 0.0, 1.0)), x[0], dx)
    return layer


def _row_crossings(p: StubbleParams, x0: float, x1: float, batch: int, src):
    """Stalks where the sensor strip crosses the crop rows at right angles.

    Rows every ``row_spacing`` from a random offset per field; in each crossing the strip covers
    ``line_width`` of the row, whose plants are ``1 / (plants_per_m2 row_spacing)`` apart, so the count is
    Poisson with mean ``plants_per_m2 row_spacing line_width`` (the same stalks per metre as without
    rows). Each stalk stands within a stalk diameter of the row centre line.
    """
    n_rows = int(math.floor((x1 - x0) / p.row_spacing)) + 1
    if isinstance(src, _FieldStreams):  # per field: its offset, then its counts
        drawn = src.per_row(lambda g: (g.uniform(0.0, p.row_spacing, size=1),
                                       g.poisson(p.plants_per_m2 * p.row_spacing * p.line_width, size=(1, n_rows))))
        offsets = np.concatenate([d[0] for d in drawn])
        counts = np.concatenate([d[1] for d in drawn])
    else:
        offsets = src.rows("uniform", 0.0, p.row_spacing)
        counts = src.rows("poisson", p.plants_per_m2 * p.row_spacing * p.line_width, shape=(n_rows,))
    row_x = x0 + offsets[:, None] + p.row_spacing * np.arange(n_rows)[None, :]  # (batch, n_rows)
    counts[row_x > x1] = 0
    rows = np.repeat(np.repeat(np.arange(batch), n_rows), counts.ravel())
    centres = np.repeat(row_x.ravel(), counts.ravel())
    centres = centres + src.ragged("uniform", counts.sum(axis=1), -p.stalk_diameter, p.stalk_diameter)
    keep = (centres >= x0) & (centres <= x1)
    return rows[keep], centres[keep]


def _stubble(p: StubbleParams, x: np.ndarray, batch: int, src) -> np.ndarray:
    """Standing stalks (flat tops of the stalk diameter) over flat residue patches."""
    layer = np.zeros((batch, x.size))
    dx = x[1] - x[0]
    stalks_per_m = p.plants_per_m2 * p.line_width  # stalks in the strip the sensors see
    if stalks_per_m > 0:
        if p.row_spacing > 0:
            rows, centres = _row_crossings(p, x[0], x[-1], batch, src)
        else:
            rows, centres, _ = _poisson_positions(stalks_per_m, x[0], x[-1], batch, src)
        heights = np.clip(src.ragged("normal", _per_field(rows, batch), p.stalk_height_mean, p.stalk_height_sd), 0.0, None)
        half = np.full(rows.size, 0.5 * p.stalk_diameter)
        _paint_max(layer, rows, centres, half, heights, np.ones_like, x[0], dx)
    if p.residue_cover > 0 and p.residue_thickness > 0:
        # Alternating renewal process: patches of mean length L, gaps of mean L (1 - f) / f, so the
        # long-run covered fraction is f.
        gap_mean = p.residue_patch_length * (1.0 - p.residue_cover) / p.residue_cover
        span = x[-1] - x[0]
        n_pairs = int(math.ceil(2.0 * span / (p.residue_patch_length + gap_mean))) + 8

        def draw(g):  # one field's patches, in its stream's order
            return (g.exponential(gap_mean, n_pairs), g.exponential(p.residue_patch_length, n_pairs),
                    g.uniform(0.0, gap_mean + p.residue_patch_length),
                    g.gamma(_RESIDUE_THICKNESS_SHAPE, p.residue_thickness / _RESIDUE_THICKNESS_SHAPE, n_pairs))

        drawn = src.per_row(draw)
        lengths = np.empty((batch, 2 * n_pairs))
        lengths[:, 0::2] = np.stack([d[0] for d in drawn])
        lengths[:, 1::2] = np.stack([d[1] for d in drawn])
        edges = (x[0] - np.array([d[2] for d in drawn]))[:, None] + np.cumsum(lengths, axis=1)
        thick = np.stack([d[3] for d in drawn])
        _paint_patches(layer, np.searchsorted(x, edges[:, 0::2]), np.searchsorted(x, edges[:, 1::2]), thick)
    return layer


def _paint_patches(layer: np.ndarray, i0: np.ndarray, i1: np.ndarray, thick: np.ndarray) -> None:
    """``layer[b, i0:i1] = max(layer[b, i0:i1], thick)`` for every patch (b, k) of (batch, k) arrays.

    The patches of a row are disjoint and in order (an alternating renewal process), so the row is
    a sequence of gaps and patches whose bounds ``0 <= i0[0] <= i1[0] <= i0[1] <= ... <= n`` never go
    back: the cover is each segment's value (0 in a gap, the patch's thickness in a patch) repeated over
    its length, for the whole batch in one call; samples outside every patch take max(layer, 0) =
    layer (the layer is never negative).
    """
    batch, n = layer.shape
    m = i0.shape[1]
    bounds = np.empty((batch, 2 * m + 2), np.intp)
    bounds[:, 0], bounds[:, -1] = 0, n
    bounds[:, 1:-1:2], bounds[:, 2:-1:2] = i0, i1
    values = np.zeros((batch, 2 * m + 1))
    values[:, 1::2] = thick
    cover = np.repeat(values.ravel(), np.diff(bounds, axis=1).ravel())
    np.maximum(layer, cover.reshape(batch, n), out=layer)


def _raised_cosine_plateau(x: np.ndarray, start: float, length: float, ramp: float) -> np.ndarray:
    """1 on [start + ramp, start + length - ramp], raised-cosine ramps, 0 outside (length >= 2 ramp)."""
    # min(clip(up), clip(down)) = clip(min(up, down)) (clip is monotone), with the ufuncs themselves:
    # numpy.clip's wrapper costs more than the work on a plateau's few hundred samples
    t = np.minimum((x - start) / ramp, (start + length - x) / ramp)
    np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
    return 0.5 * (1.0 - np.cos(np.pi * t))


def _plateaus(rate, length_mean, ramp, height, x, batch, src, combine) -> np.ndarray:
    """Plateaus of Poisson starts, exponential lengths and heights drawn as ``height`` = (generator
    method, its arguments), combined where they overlap."""
    layer = np.zeros((batch, x.size))
    if rate == 0.0:
        return layer
    rows, starts, counts = _poisson_positions(rate, x[0], x[-1], batch, src)
    lengths = 2.0 * ramp + src.ragged("exponential", counts, length_mean)
    heights = src.ragged(height[0], counts, *height[1:])
    dx = x[1] - x[0]
    for b, s, length, h in zip(rows, starts, lengths, heights):
        a = max(int((s - x[0]) / dx), 0)
        e = min(int((s + length - x[0]) / dx) + 2, x.size)
        seg = h * _raised_cosine_plateau(x[a:e], s, length, ramp)
        layer[b, a:e] = combine(layer[b, a:e], seg)
    return layer


def _ruts(p: RutParams, x, batch, src) -> np.ndarray:
    """Rut depth (>= 0) along the tyre tracks; overlapping ruts take the deeper."""
    return _plateaus(p.density, p.length_mean, p.edge_length, ("exponential", p.depth_mean), x, batch, src,
                     np.maximum)


def _steps(p: StepParams, x, batch, src) -> np.ndarray:
    """Level plateaus (either sign) across the working width; overlapping plateaus add."""
    return _plateaus(p.density, p.length_mean, p.ramp_length, ("normal", 0.0, p.height_sd), x, batch, src, np.add)


def _sinkage(p: ContactParams, n_points: int, dx: float, batch: int, src) -> np.ndarray:
    """Wheel sinkage along the line: mean + Gaussian-correlated variation, never negative.

    White noise smoothed by a Gaussian kernel of standard deviation sigma has the correlation
    ``exp(-r^2 / (4 sigma^2))``; sigma = l / 2 gives the correlation length l (the smoothing is
    periodic along the line, :func:`_smooth_periodic`). The result is rescaled by the kernel's energy
    so its standard deviation is ``sinkage_sd``.
    """
    out = np.full((batch, n_points), p.sinkage)
    if p.sinkage_sd == 0.0:
        return out
    sigma = 0.5 * p.sinkage_correlation_length / dx
    impulse = np.zeros(int(8 * sigma) + 1)
    impulse[impulse.size // 2] = 1.0
    gain = math.sqrt(float(np.sum(ndimage.gaussian_filter1d(impulse, sigma, mode="constant") ** 2)))
    noise = _smooth_periodic(src.rows("standard_normal", shape=(n_points,)), sigma)
    return np.clip(out + p.sinkage_sd * noise / gain, 0.0, None)


def _smooth_periodic(white: np.ndarray, sigma: float) -> np.ndarray:
    """Each row smoothed by scipy's Gaussian kernel of ``sigma`` samples (truncated at 4 sigma and
    normalised, as ``ndimage.gaussian_filter1d``), the row taken as periodic (its ``mode="wrap"``).

    The same sums in another order: each row extended periodically by the kernel's reach r on both
    sides and convolved with the kernel by FFT on a fast length (at least n + 4 r, so nothing wraps
    round), the n sums whose kernel lies inside the extension kept. Rows shorter than the kernel are
    left to ndimage (which wraps them several times).
    """
    n = white.shape[1]
    reach = int(4.0 * sigma + 0.5)
    if reach >= n:
        return ndimage.gaussian_filter1d(white, sigma, axis=1, mode="wrap")
    kernel = np.exp(-0.5 / sigma**2 * np.arange(-reach, reach + 1) ** 2)
    kernel /= kernel.sum()
    length = fft.next_fast_len(n + 4 * reach, real=True)
    gain = fft.rfft(kernel, n=length)
    out = np.empty_like(white)
    extended = np.zeros((min(white.shape[0], _SYNTH_BLOCK), length))  # zero beyond n + 2 r
    for r0 in range(0, white.shape[0], _SYNTH_BLOCK):  # a block of rows at a time, in cache
        rows = slice(r0, min(white.shape[0], r0 + _SYNTH_BLOCK))
        ext = extended[:rows.stop - rows.start]
        ext[:, :reach], ext[:, reach:reach + n], ext[:, reach + n:n + 2 * reach] = \
            white[rows, n - reach:], white[rows], white[rows, :reach]
        spectrum = fft.rfft(ext, axis=1)
        spectrum *= gain
        out[rows] = fft.irfft(spectrum, n=length, axis=1)[:, 2 * reach:2 * reach + n]
    return out


@dataclass(frozen=True, eq=False)
class FieldSurface:
    """``batch`` realised fields on one uniform grid ``x``. Layers are (batch, n) arrays in metres.

    ``soil`` is the soil surface of the tine line (the true depth reference); ``tyre`` the soil of the
    tyre tracks before the tyres' enveloping; ``clods`` and ``stubble`` heights above ``soil`` on the
    sensor line (>= 0); ``sinkage`` the static sinkage of the pendulum wheel (>= 0, m down).
    """

    x: np.ndarray
    soil: np.ndarray
    tyre: np.ndarray
    clods: np.ndarray
    stubble: np.ndarray
    sinkage: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=float)
        if x.ndim != 1 or x.size < 2:
            raise ModelError(f"FieldSurface: x must be a 1-D grid of at least 2 points, got shape {x.shape}")
        if self.sinkage is None:
            object.__setattr__(self, "sinkage", np.zeros_like(self.soil))
        for name in LAYERS:
            arr = getattr(self, name)
            if arr.ndim != 2 or arr.shape[1] != x.size:
                raise ModelError(f"FieldSurface: {name} must be (batch, {x.size}), got {arr.shape}")
        shapes = {getattr(self, name).shape for name in LAYERS}
        if len(shapes) != 1:
            raise ModelError(f"FieldSurface: layers differ in shape: {sorted(shapes)}")
        # constants of the sampling hot path
        object.__setattr__(self, "_inv_dx", 1.0 / float(x[1] - x[0]))
        object.__setattr__(self, "_last", x.size - 1)
        object.__setattr__(self, "_row_offsets", np.arange(self.soil.shape[0], dtype=np.intp) * x.size)

    # --- grid -----------------------------------------------------------------------------------
    @property
    def batch(self) -> int:
        return self.soil.shape[0]

    @property
    def dx(self) -> float:
        """Grid spacing (m)."""
        return self._cache["dx"] if "dx" in self._cache else self._cache.setdefault("dx", float(self.x[1] - self.x[0]))

    # --- sampling -------------------------------------------------------------------------------
    def _layer(self, layer: str | np.ndarray) -> np.ndarray:
        if isinstance(layer, str):
            if layer not in LAYERS:
                raise ModelError(f"unknown surface layer {layer!r}; one of {', '.join(LAYERS)}")
            return getattr(self, layer)
        arr = np.asarray(layer, dtype=float)
        if arr.shape != self.soil.shape:
            raise ModelError(f"layer must be shaped {self.soil.shape} like the surface, got {arr.shape}")
        return arr

    def sample(self, layer: str | np.ndarray, x_query: np.ndarray) -> np.ndarray:
        """Linear interpolation of a (batch, n) layer at ``x_query`` (m).

        ``x_query`` of shape (batch,) gives one point per field, (batch, m) m points per field; a 1-D
        query whose length is not ``batch`` is taken as m common points and returns (batch, m) (use
        :meth:`sample_common` when m may equal batch). Points outside the grid raise ModelError.
        """
        arr = self._layer(layer)
        xq = np.asarray(x_query, dtype=float)
        if xq.ndim == 1 and xq.shape[0] == self.batch:
            return self.sample_rows(arr, xq)
        if xq.ndim == 1:
            return self.sample_common(arr, xq)
        if xq.shape[:1] != (self.batch,) or xq.ndim > 2:
            raise ModelError(f"x_query must be (batch,), (batch, m) or (m,), batch = {self.batch}; got {xq.shape}")
        i, frac = self._locate(xq)
        n = self.x.size
        rows = np.arange(self.batch).reshape((-1,) + (1,) * (xq.ndim - 1))
        flat = arr.reshape(-1)
        k = rows * n + i
        return flat[k] * (1.0 - frac) + flat[k + 1] * frac

    def sample_rows(self, layer: str | np.ndarray, x_query: np.ndarray) -> np.ndarray:
        """One point per field, ``x_query`` (batch,): the simulator's per-step hot path.

        Same result as :meth:`sample`; the flat index of each row's cell is ``b n + i``, with the row
        offsets ``b n`` computed once per surface.
        """
        arr = layer if isinstance(layer, np.ndarray) and layer.shape == self.soil.shape else self._layer(layer)
        if not isinstance(x_query, np.ndarray) or x_query.shape != self._row_offsets.shape:
            x_query = np.asarray(x_query, dtype=float)
            if x_query.shape != self._row_offsets.shape:
                raise ModelError(f"x_query must be (batch,) = ({self.batch},), got {x_query.shape}")
        return self._lerp_rows(arr, x_query, self._row_offsets)

    def sample_steps(self, layer: str | np.ndarray, x_query: np.ndarray) -> np.ndarray:
        """The same (m,) points in every field, returned as (m, batch): one row per simulator step.

        Bit for bit what :meth:`sample_rows` gives at each point (same arithmetic, broadcast over the
        steps), so a block of steps sampled at once equals the steps sampled one by one.
        """
        arr = layer if isinstance(layer, np.ndarray) and layer.shape == self.soil.shape else self._layer(layer)
        xq = np.asarray(x_query, dtype=float).reshape(-1, 1)
        return self._lerp_rows(arr, xq, self._row_offsets)

    def _lerp_rows(self, arr: np.ndarray, x_query: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        # Linear interpolation at grid position pos = (x - x0) / dx of each row: cell i = floor(pos)
        # (pos >= 0), flat index b n + i, value a + (b - a) frac. x_query broadcasts against offsets.
        pos = (x_query - self.x[0]) * self._inv_dx
        lo, hi = pos.min(), pos.max()
        if not (lo >= -1e-9 and hi <= self._last + 1e-9):  # NaN fails too
            self._locate(np.asarray(x_query, dtype=float))  # raises the message
        i = pos.astype(np.intp)  # pos >= -1e-9 truncates to 0
        np.minimum(i, self._last - 1, out=i)  # (np.clip's wrapper costs more than the work here)
        frac = pos - i
        k = i + offsets
        flat = arr.reshape(-1)
        a = flat[k]
        return a + (flat[k + 1] - a) * frac

    def sample_common(self, layer: str | np.ndarray, x_query: np.ndarray) -> np.ndarray:
        """The same (m,) points in every field: returns (batch, m)."""
        arr = self._layer(layer)
        i, frac = self._locate(np.asarray(x_query, dtype=float).reshape(-1))
        return arr[:, i] * (1.0 - frac) + arr[:, i + 1] * frac

    def _locate(self, xq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Uniform grid: the cell index is arithmetic, no search.
        pos = (xq - self.x[0]) / self.dx
        last = self.x.size - 1
        # one min and one max; NaN fails both comparisons, so non-finite queries are caught too
        if xq.size and not (pos.min() >= -1e-9 and pos.max() <= last + 1e-9):
            raise ModelError(
                f"x outside the field surface [{self.x[0]:.3f}, {self.x[-1]:.3f}] m "
                f"(got {np.nanmin(xq):.3f} .. {np.nanmax(xq):.3f} m)"
            )
        np.clip(pos, 0.0, last, out=pos)
        i = np.minimum(pos.astype(np.intp), last - 1)
        return i, pos - i

    # --- tyres ----------------------------------------------------------------------------------
    def tyre_enveloped(self, contact_length_m: float) -> np.ndarray:
        """Tyre-track height seen by a tyre: moving average over its contact patch, (batch, n), cached.

        The window is the odd number of samples nearest to ``contact_length_m`` (at least one), so it is
        centred on the axle and introduces no shift.
        """
        if not (contact_length_m > 0 and math.isfinite(contact_length_m)):
            raise ModelError(f"contact_length_m must be > 0, got {contact_length_m!r}")
        half = int(round(0.5 * contact_length_m / self.dx))
        key = ("tyre", half)
        if key not in self._cache:
            self._cache[key] = ndimage.uniform_filter1d(self.tyre, size=2 * half + 1, axis=1, mode="nearest")
        return self._cache[key]

    def tyre_input(self, x_query: np.ndarray, contact_length_m: float) -> np.ndarray:
        """Enveloped tyre-track height (m) at ``x_query`` (shapes as :meth:`sample`)."""
        return self.sample(self.tyre_enveloped(contact_length_m), x_query)

    def top(self) -> np.ndarray:
        """Highest surface on the sensor line: soil + max(clods, stubble), (batch, n)."""
        if "top" not in self._cache:
            self._cache["top"] = self.soil + np.maximum(self.clods, self.stubble)
        return self._cache["top"]


def realise_field(
    field: FieldParams,
    length_m: float,
    *,
    batch: int,
    rng: np.random.Generator,
    dx: float = 0.01,
    lead_m: float = 6.0,
) -> FieldSurface:
    """Draw ``batch`` random fields of a pass of ``length_m`` (m) from one generator.

    The grid runs from ``-lead_m - 1`` to ``length_m + lead_m`` at spacing ``dx`` so the tyres ahead of
    the tine and the sensors before and after it stay on the surface during the whole pass.
    """
    if not isinstance(rng, np.random.Generator):
        raise ModelError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ModelError(f"batch must be a whole number >= 1, got {batch!r}")
    return _realise(field, length_m, _OneStream(rng, int(batch)), dx, lead_m)


def realise_fields(
    field: FieldParams,
    length_m: float,
    generators: list[np.random.Generator],
    *,
    dx: float = 0.01,
    lead_m: float = 6.0,
) -> FieldSurface:
    """One random field per generator: exactly the fields ``realise_field(..., batch=1, rng=g)`` gives
    for each ``g``, stacked, but drawn and prepared for the whole batch at once (each generator is only
    asked for its own field's numbers, in the same order)."""
    gens = list(generators)
    if not gens or not all(isinstance(g, np.random.Generator) for g in gens):
        raise ModelError("realise_fields needs a non-empty list of numpy.random.Generator, one per field")
    blocks = row_blocks(len(gens), _FIELDS_PER_THREAD)
    if len(blocks) < 2:
        return _realise(field, length_m, _FieldStreams(gens), dx, lead_m)
    # Each field is drawn from its own generator and prepared row by row, so a block of the batch drawn
    # on its own is those rows of the whole: the blocks are drawn on threads and stacked.
    layers = {}
    fft_workers = max(1, cpus() // len(blocks))  # the blocks' threads share the CPUs, no threads in threads

    def part(a: int, b: int) -> np.ndarray:
        surface = _realise(field, length_m, _FieldStreams(gens[a:b]), dx, lead_m, fft_workers)
        for name in LAYERS:  # each thread copies its rows in (the first to finish sizes the layers)
            arr = getattr(surface, name)
            layers.setdefault(name, np.empty((len(gens), arr.shape[1])))[a:b] = arr
        return surface.x

    grids = on_threads(part, blocks)
    return FieldSurface(x=grids[0], **layers)


def _realise(field: FieldParams, length_m: float, src, dx: float, lead_m: float,
             fft_workers: int | None = None) -> FieldSurface:
    for name, value in (("length_m", length_m), ("dx", dx)):
        if not (math.isfinite(value) and value > 0):
            raise ModelError(f"{name} must be > 0, got {value!r}")
    if not (math.isfinite(lead_m) and lead_m >= 0):
        raise ModelError(f"lead_m must be >= 0, got {lead_m!r}")
    nyquist = 0.5 / dx
    if field.surface.n_max > nyquist:
        raise ModelError(
            f"surface.n_max {field.surface.n_max:g} 1/m is above the grid's Nyquist frequency "
            f"{nyquist:g} 1/m; use dx <= {0.5 / field.surface.n_max:g} m"
        )
    x0 = -lead_m - 1.0
    n_points = int(round((length_m + lead_m - x0) / dx)) + 1
    x = x0 + dx * np.arange(n_points)
    batch = src.batch
    tine, tyre = synthesise_profiles(field.surface, n_points, dx, batch=batch, rng=src, workers=fft_workers)
    steps = _steps(field.steps, x, batch, src)
    ruts = _ruts(field.ruts, x, batch, src)
    return FieldSurface(
        x=x,
        soil=tine + steps,
        tyre=tyre + steps - ruts,
        clods=_clods(field.clods, x, batch, src),
        stubble=_stubble(field.stubble, x, batch, src),
        sinkage=_sinkage(field.contact, n_points, dx, batch, src),
    )
