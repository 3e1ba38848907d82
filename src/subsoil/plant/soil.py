"""The soil of the twin: bulk-density and moisture fields, draught and vertical force on the tine.

Section ``[soil]`` of a field preset. Dry bulk density at the reference depth and moisture are
independent stationary Gaussian random fields (GSTools ``SRF``) with the given mean, standard deviation
and correlation length. The correlation length is the *integral scale* of the covariance, which is what
GSTools calls ``len_scale`` for both its ``Gaussian`` and ``Exponential`` models.

Bulk density changes with depth along a linear profile (a plough pan makes it denser lower down)::

    rho(d) = rho_ref + g (d - d_ref)        g = bulk_density_depth_gradient [Mg m^-3 per m]

The draught on the tine is the field's draught model (:mod:`subsoil.plant.draught`) at the actual
depth and the density *at that depth*; it cannot pull the tine forward, so it is clipped at zero when
the tine is (nearly) out of the soil. The vertical soil force is a fixed fraction of the draught and
pushes the tine down (the sign convention of ``f_s`` in :mod:`subsoil.plant.tractor`).
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from functools import lru_cache

import gstools as gs
import numpy as np
from scipy.signal import lfilter

from ..config import param
from ..errors import ConfigError, DataError
from .draught import N_PER_KN, DraughtModel, load_draught_model

__all__ = [
    "SoilParams",
    "COVARIANCES",
    "realise_soil",
    "realise_soil_grid",
    "realise_soil_line",
    "realise_soil_lines",
    "bulk_density_at_depth",
    "draught_n",
    "vertical_force_n",
    "soil_draught_model",
    "N_PER_KN",
]

#: Covariance models a preset may name (GSTools classes).
COVARIANCES = ("gaussian", "exponential")
_GS_MODELS = {"gaussian": gs.Gaussian, "exponential": gs.Exponential}
_SEED_SPAN = 2**31 - 1  # GSTools seeds are non-negative 32-bit integers


@dataclass(frozen=True)
class SoilParams:
    """Soil of a field (section ``[soil]`` of a field preset)."""

    bulk_density_mean: float = param("Mg/m^3", gt=0, doc="mean dry bulk density at the reference depth")
    bulk_density_sd: float = param("Mg/m^3", ge=0, doc="standard deviation of dry bulk density")
    bulk_density_corr_length: float = param("m", gt=0, doc="integral scale of the bulk-density field")
    bulk_density_depth_gradient: float = param("Mg/m^3/m", doc="change of bulk density per metre deeper")
    reference_depth: float = param("m", gt=0, doc="depth at which the bulk-density field is defined")
    moisture_mean: float = param("%", gt=0, lt=100, doc="mean gravimetric moisture content")
    moisture_sd: float = param("%", ge=0, doc="standard deviation of moisture content")
    moisture_corr_length: float = param("m", gt=0, doc="integral scale of the moisture field")
    covariance: str = param("", choices=COVARIANCES, doc="covariance model of both fields")
    draught_model: str = param("", doc="compaction preset (or TOML path) with the soil's true draught model")
    vertical_force_fraction: float = param("1", ge=0, doc="vertical soil force on the tine / draught")
    load_cell_noise: float = param("1", ge=0, lt=1, doc="relative standard deviation of the draught load cell")
    moisture_sensor_noise: float = param("%", ge=0, doc="standard deviation of the NIR moisture sensor")

    def __post_init__(self) -> None:
        if self.moisture_sd >= self.moisture_mean:
            raise ConfigError(f"soil: moisture_sd ({self.moisture_sd:g} %) must be below moisture_mean")


@lru_cache(maxsize=16)
def _load_model(name: str) -> DraughtModel:
    return load_draught_model(name)


def soil_draught_model(soil: SoilParams) -> DraughtModel:
    """The :class:`~subsoil.plant.draught.DraughtModel` that is the soil's truth."""
    return _load_model(soil.draught_model)


def _seeds(rng: np.random.Generator, n: int) -> list[int]:
    return [int(s) for s in rng.integers(0, _SEED_SPAN, size=n)]


def _field(soil: SoilParams, which: str, dim: int) -> tuple[gs.CovModel, float]:
    mean, sd, length = {
        "rho": (soil.bulk_density_mean, soil.bulk_density_sd, soil.bulk_density_corr_length),
        "w": (soil.moisture_mean, soil.moisture_sd, soil.moisture_corr_length),
    }[which]
    return _GS_MODELS[soil.covariance](dim=dim, var=sd**2, len_scale=length), mean


def _draw(soil: SoilParams, which: str, pos: tuple, mesh_type: str, seed: int) -> np.ndarray:
    model, mean = _field(soil, which, len(pos))
    if model.var == 0.0:
        shape = tuple(len(p) for p in pos) if mesh_type == "structured" else np.shape(pos[0])
        return np.full(shape, mean)
    srf = gs.SRF(model, mean=mean, seed=seed)
    return np.asarray(srf(pos, mesh_type=mesh_type), float)


def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")
    return rng


def realise_soil(soil: SoilParams, x_m, y_m=None, *, batch: int = 1,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random bulk density at the reference depth and moisture at points, one realisation per row.

    Parameters
    ----------
    soil : SoilParams
    x_m : array_like, shape (n,)
        Positions along a pass [m] (1-D), or easting-like coordinates with ``y_m``.
    y_m : array_like, shape (n,), optional
        Second coordinate [m]; when given the fields are 2-D and sampled at ``(x_m, y_m)``.
    batch : int
        Independent realisations (e.g. one per simulated pass).
    rng : numpy.random.Generator
        Source of the GSTools seeds, so one generator reproduces a whole study.

    Returns
    -------
    rho : ndarray, shape (batch, n)
        Dry bulk density at ``soil.reference_depth`` [Mg m^-3].
    moisture : ndarray, shape (batch, n)
        Gravimetric moisture [%], clipped at zero.
    """
    rng = _check_rng(rng)
    x = np.asarray(x_m, float).ravel()
    if not np.all(np.isfinite(x)):
        raise DataError("realise_soil: x_m must be finite")
    if y_m is None:
        pos: tuple = (x,)
    else:
        y = np.asarray(y_m, float).ravel()
        if y.shape != x.shape or not np.all(np.isfinite(y)):
            raise DataError("realise_soil: y_m must be finite and the same length as x_m")
        pos = (x, y)
    if int(batch) < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    rho = np.empty((int(batch), x.size))
    w = np.empty_like(rho)
    for i, (s_rho, s_w) in enumerate(zip(_seeds(rng, batch), _seeds(rng, batch))):
        rho[i] = _draw(soil, "rho", pos, "unstructured", s_rho)
        w[i] = _draw(soil, "w", pos, "unstructured", s_w)
    return rho, np.maximum(w, 0.0)


#: Largest line drawn by a dense Cholesky factor (smooth covariances); longer lines use GSTools.
_DENSE_MAX = 1500


@lru_cache(maxsize=4)
def _line_factor(model_name: str, var: float, length: float, dx: float, n: int) -> np.ndarray:
    # Lower Cholesky factor of the covariance on a regular line (same GSTools model and integral scale
    # as the 2-D fields), so a draw is one matrix-vector product. A relative jitter of 1e-10 on the
    # diagonal keeps the smooth Gaussian covariance numerically positive definite.
    lags = dx * np.arange(n)
    model = _GS_MODELS[model_name](dim=1, var=var, len_scale=length)
    cov = model.covariance(np.abs(lags[:, None] - lags[None, :]))
    return np.linalg.cholesky(cov + 1e-10 * var * np.eye(n))


def _ar1(model: gs.CovModel, dx: float, e: np.ndarray) -> np.ndarray:
    """Exponential covariance on the grid ``dx k``, one line per row of the standard normals ``e``
    (..., n): exp(-r/l) on a regular grid is exactly an AR(1) (Ornstein-Uhlenbeck) sequence,
    x_0 ~ N(0, var), x_k = phi x_{k-1} + sqrt(var (1 - phi^2)) e_k with phi = exp(-dx/l)."""
    phi = float(model.covariance(dx) / model.var)
    x = np.empty(e.shape)
    x[..., 0] = math.sqrt(model.var) * e[..., 0]
    if e.shape[-1] > 1:
        x[..., 1:] = lfilter([math.sqrt(model.var * (1.0 - phi**2))], [1.0, -phi], e[..., 1:], axis=-1,
                             zi=phi * x[..., :1])[0]
    return x


def _line_draw(model: gs.CovModel, model_name: str, dx: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean Gaussian draw with ``model``'s covariance at ``dx k``, k < n."""
    if model_name == "exponential":
        return _ar1(model, dx, rng.standard_normal(n))
    if n <= _DENSE_MAX:
        return _line_factor(model_name, float(model.var), float(model.len_scale), float(dx), int(n)) @ rng.standard_normal(n)
    srf = gs.SRF(model, mean=0.0, seed=int(rng.integers(0, _SEED_SPAN)))
    return np.asarray(srf((dx * np.arange(n),), mesh_type="unstructured"), float)


def realise_soil_line(soil: SoilParams, x0_m: float, dx_m: float, n: int, *, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """One realisation of bulk density and moisture on the regular line ``x0 + dx k`` (k < n).

    For the passes of the simulator: the same statistics as :func:`realise_soil` (the same GSTools
    covariance), drawn exactly without building a random field per pass — an AR(1) recursion for the
    exponential covariance, a cached Cholesky factor for others (GSTools beyond a few thousand
    points). Returns ``(rho, moisture)``, each (n,), moisture clipped at zero.
    """
    rng = _check_rng(rng)
    if not (math.isfinite(x0_m) and math.isfinite(dx_m) and dx_m > 0 and int(n) >= 1):
        raise DataError("realise_soil_line: need a finite start, a spacing > 0 and at least one point")
    out = []
    for model, mean in _line_models(soil):
        if model.var == 0.0:
            out.append(np.full(int(n), mean))
            continue
        out.append(mean + _line_draw(model, soil.covariance, float(dx_m), int(n), rng))
    return out[0], np.maximum(out[1], 0.0)


@lru_cache(maxsize=8)
def _line_models(soil: SoilParams) -> tuple[tuple[gs.CovModel, float], ...]:
    """The line covariance models and means of bulk density and moisture (building a GSTools model
    costs about what drawing the lines of a few fields does; the draws only read them)."""
    return tuple(_field(soil, which, 1) for which in ("rho", "w"))


def realise_soil_lines(soil: SoilParams, x0_m: float, dx_m: float, n: int, generators: list[np.random.Generator]
                       ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`realise_soil_line` for one line per generator, (batch, n) each: the same numbers, with the
    covariance models built once and the exponential covariance's recursion run for the whole batch."""
    gens = [_check_rng(g) for g in generators]
    if not (math.isfinite(x0_m) and math.isfinite(dx_m) and dx_m > 0 and int(n) >= 1) or not gens:
        raise DataError("realise_soil_lines: need a finite start, a spacing > 0, at least one point and one generator")
    n = int(n)
    models = _line_models(soil)
    out = [np.empty((len(gens), n)) for _ in models]
    if soil.covariance == "exponential":  # per generator its rho normals, then its moisture normals
        e = np.empty((len(models), len(gens), n))
        for i, g in enumerate(gens):
            for v, (model, _) in enumerate(models):
                if model.var != 0.0:
                    e[v, i] = g.standard_normal(n)
        for v, (model, mean) in enumerate(models):
            out[v][:] = mean if model.var == 0.0 else mean + _ar1(model, float(dx_m), e[v])
    else:
        for i, g in enumerate(gens):
            for v, (model, mean) in enumerate(models):
                out[v][i] = mean if model.var == 0.0 else mean + _line_draw(model, soil.covariance, float(dx_m), n, g)
    return out[0], np.maximum(out[1], 0.0)


def realise_soil_grid(soil: SoilParams, x_m, y_m, *, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One 2-D realisation on the structured grid ``x_m`` (nx,) by ``y_m`` (ny,): arrays ``(ny, nx)``.

    Returns bulk density at the reference depth [Mg m^-3] and moisture [%] (clipped at zero), indexed
    ``[iy, ix]`` like an image with rows along y.
    """
    rng = _check_rng(rng)
    x = np.asarray(x_m, float).ravel()
    y = np.asarray(y_m, float).ravel()
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise DataError("realise_soil_grid: coordinates must be finite")
    s_rho, s_w = _seeds(rng, 2)
    # GSTools' structured output is indexed [ix, iy]; transpose to [iy, ix]
    rho = _draw(soil, "rho", (x, y), "structured", s_rho).T
    w = _draw(soil, "w", (x, y), "structured", s_w).T
    return rho, np.maximum(w, 0.0)


def bulk_density_at_depth(soil: SoilParams, rho_ref, depth_m, depth_gradient=None) -> np.ndarray:
    """Dry bulk density [Mg m^-3] at ``depth_m`` [m] from its value ``rho_ref`` at the reference depth.

    ``depth_gradient`` [Mg m^-3 per m] overrides the preset's (e.g. a spatially varying one).
    """
    g = soil.bulk_density_depth_gradient if depth_gradient is None else np.asarray(depth_gradient, float)
    return np.asarray(rho_ref, float) + g * (np.asarray(depth_m, float) - soil.reference_depth)


def draught_n(soil: SoilParams, rho_ref, moisture_pct, depth_m, *, depth_gradient=None) -> np.ndarray:
    """True draught on the tine [N] at the actual depth ``depth_m`` [m] (arrays broadcast).

    ``rho_ref`` is bulk density at the reference depth (what :func:`realise_soil` returns); the density
    at the working depth follows the preset's depth gradient. Non-positive depth (tine out of the
    soil) and regression values below zero give zero draught. ``depth_gradient`` as in
    :func:`bulk_density_at_depth`.
    """
    depth = np.asarray(depth_m, float)
    rho = bulk_density_at_depth(soil, rho_ref, depth, depth_gradient)
    kn = soil_draught_model(soil).draught_kn(rho, moisture_pct, depth)
    return np.where(depth > 0.0, np.maximum(kn, 0.0), 0.0) * N_PER_KN


def vertical_force_n(draught: np.ndarray, soil: SoilParams) -> np.ndarray:
    """Vertical soil force on the tine [N], positive down (``f_s`` of the tractor model)."""
    return soil.vertical_force_fraction * np.asarray(draught, float)
