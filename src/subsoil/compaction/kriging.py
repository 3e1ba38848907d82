"""Ordinary kriging of point values to a grid, with an automatic variogram fit and the kriging variance.

The variogram is estimated with GSTools (``vario_estimate``, on a random subsample for large surveys)
and fitted with ``CovModel.fit_variogram`` for each candidate model the preset lists (``[kriging]
models``: exponential, spherical, Gaussian, each with a nugget); the best coefficient of determination
wins. The default leaves the Gaussian model out. On survey lines its parabolic start fits the smooth
along-line lags best, so the r2 choice took it on about half of the twin's fields; it then put the
narrow features a line crosses (wheel-track lanes a few metres wide) into the nugget (4-7 % of the
sill against 1 % for the spherical model, on noise-free data) and smoothed them away. Maps kriged
from the *noise-free* density were 75 % worse with it (0.0177 against 0.0101 Mg m^-3; twice the
error over the lanes; ``analysis/README.md``). Soil properties are rough at short range: the
Gaussian model is the exception a user asks for, not the default.

GSTools' ``krige.Ordinary`` solves one global system, which does not scale to a 10^5-point survey, and
GSTools has no moving neighbourhood. So the kriging itself is a moving-neighbourhood ordinary kriging:
for every grid node ``x0`` the ``k`` nearest samples (scipy ``cKDTree``) give the system::

    [ K   1 ] [lambda]   [k0]       K_ij = C(|x_i - x_j|) + nugget delta_ij   (nugget = measurement error)
    [ 1^T 0 ] [  mu  ] = [ 1]       k0_i = C(|x_i - x0|)

    z*(x0)        = lambda^T z
    sigma^2(x0)   = C(0) - lambda^T k0 - mu

which is GSTools' ``Ordinary(..., exact=False, cond_err="nugget")`` restricted to the neighbourhood
(with ``k >= n`` it is the same estimator; a test holds them to each other). The systems of a block of
nodes are solved together by ``numpy.linalg.solve``. The nugget is treated as measurement error, so the
map estimates the smooth field and the variance is that of the smooth field's estimate.

Building the systems is most of the cost, so each block builds only what differs between its
entries: ``K`` is symmetric with ``C(0) + nugget`` on its diagonal, so the covariance is evaluated on
the ``k (k - 1) / 2`` distinct pairs of each neighbourhood (squared differences and one square
root rather than ``hypot``) and gathered into the matrices. The blocks are independent and numpy
releases the GIL in them, so they run on ``workers`` threads; each node's numbers do not depend on
the number of threads. :func:`_reference_krige_points` is the direct formulation (every entry of
every matrix, one thread), which the tests and ``benchmarks/kriging_speed.py`` hold the fast one to
(1e-12 Mg m^-3: the two differ only in the rounding of the distances).

With fewer than ``idw_min_points`` samples a variogram cannot be fitted credibly: inverse-distance
weighting is used instead, with a warning, and the variance band is NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gstools as gs
import numpy as np
from scipy.spatial import cKDTree

from ..config import param
from ..errors import DataError
from ..threads import cpus, map_on

__all__ = ["KrigingParams", "Variogram", "fit_variogram", "krige_points", "MapGrid", "grid_axes", "krige_grid",
           "idw_points", "default_workers"]

_CANDIDATES = {"exponential": gs.Exponential, "gaussian": gs.Gaussian, "spherical": gs.Spherical}
_BIN_POWER = 1.5  # spacing exponent of the variogram lag classes
#: grid nodes solved per batch: 128 x 33 x 33 doubles (1.1 MB) and their temporaries stay in the CPU's
#: cache, which made the block 2.5 times quicker than 2048 nodes (18 MB) a block
_BLOCK = 128
_REFERENCE_BLOCK = 2048  # the direct formulation's block, as it always was


@dataclass(frozen=True)
class KrigingParams:
    """Section ``[kriging]`` of the mapping preset."""

    neighbours: int = param("1", gt=0, doc="samples in each node's moving neighbourhood")
    variogram_bins: int = param("1", gt=2, doc="lag classes of the empirical variogram")
    variogram_max_lag_fraction: float = param("1", gt=0, le=1, doc="largest lag / diagonal of the survey")
    variogram_sample: int = param("1", gt=10, doc="points subsampled for the empirical variogram")
    models: tuple[str, ...] = param("", choices=tuple(_CANDIDATES),
                                    doc="variogram models to fit; the best-fitting one is kriged with")
    min_nugget_fraction: float = param("1", ge=0, lt=1, doc="least nugget / total sill of a fitted model")
    idw_min_points: int = param("1", gt=0, doc="below this many samples use IDW (with a warning)")
    idw_power: float = param("1", gt=0, doc="inverse-distance exponent")
    max_extrapolation: float = param("m", gt=0, doc="nodes farther than this from every sample are left empty")


@dataclass(frozen=True)
class Variogram:
    """A fitted variogram: the GSTools model and how well it fits the empirical one."""

    model: gs.CovModel
    name: str
    r2: float
    bin_center_m: np.ndarray = field(repr=False)
    gamma: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        return {"model": self.name, "sill": float(self.model.var), "nugget": float(self.model.nugget),
                "len_scale_m": float(self.model.len_scale), "integral_scale_m": float(self.model.integral_scale),
                "r2": float(self.r2)}


def fit_variogram(x_m, y_m, values, params: KrigingParams, *, seed: int = 0) -> Variogram:
    """Estimate the empirical variogram and fit the best candidate model (with nugget)."""
    x, y, z = (np.asarray(a, float) for a in (x_m, y_m, values))
    diag = float(np.hypot(np.ptp(x), np.ptp(y)))
    if diag <= 0:
        raise DataError("variogram: all samples are at one location")
    # lag classes widen with distance (edges ~ u^1.5): the short lags that fix nugget and range get
    # more, narrower classes, the long ones that only confirm the sill fewer
    edges = params.variogram_max_lag_fraction * diag * np.linspace(0.0, 1.0, params.variogram_bins + 1) ** _BIN_POWER
    sample = params.variogram_sample if z.size > params.variogram_sample else None
    center, gamma, counts = gs.vario_estimate((x, y), z, edges, sampling_size=sample, sampling_seed=seed,
                                              return_counts=True)
    ok = counts > 0
    center, gamma = center[ok], gamma[ok]
    var = float(np.var(z))
    if center.size < 3 or var <= 0:
        raise DataError("variogram: too few distinct lags or no variation to fit")
    best = None
    for name in params.models:
        cls = _CANDIDATES[name]
        model = cls(dim=2, var=var, len_scale=diag / 10, nugget=0.1 * var)
        try:
            model.len_scale_bounds = [diag / 1000, 2 * diag]  # keep the fit away from degenerate ranges
            _, _, r2 = model.fit_variogram(center, gamma, nugget=True, return_r2=True)
            floor = params.min_nugget_fraction * (model.var + model.nugget)
            if model.nugget < floor:
                # a zero nugget on dense track data makes the kriging systems singular (Gaussian model
                # above all); sensor data always has some: hold it at the floor and refit the rest
                model.nugget = floor
                _, _, r2 = model.fit_variogram(center, gamma, nugget=False, return_r2=True)
        except (RuntimeError, ValueError):  # curve_fit did not converge for this candidate
            continue
        if np.isfinite(r2) and (best is None or r2 > best.r2):
            best = Variogram(model, name, float(r2), center, gamma)
    if best is None:
        raise DataError("variogram: no candidate model could be fitted")
    return best


def _neighbourhoods(x_m, y_m, values, targets_x, targets_y, neighbours: int, max_distance: float):
    pts = np.column_stack([np.asarray(x_m, float), np.asarray(y_m, float)])
    z = np.asarray(values, float)
    tgt = np.column_stack([np.asarray(targets_x, float).ravel(), np.asarray(targets_y, float).ravel()])
    k = int(min(neighbours, z.size))
    dist, idx = cKDTree(pts).query(tgt, k=k, workers=-1)
    dist, idx = dist.reshape(len(tgt), k), idx.reshape(len(tgt), k)
    use = np.flatnonzero(dist[:, 0] <= max_distance)
    return pts, z, dist, idx, k, use


def default_workers() -> int:
    """Threads the kriging uses by default: the CPUs this process may run on."""
    return cpus()


def krige_points(x_m, y_m, values, targets_x, targets_y, model: gs.CovModel, neighbours: int,
                 max_distance: float = np.inf, *, workers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Moving-neighbourhood ordinary kriging at target points; returns (estimate, variance).

    Targets whose nearest sample is farther than ``max_distance`` [m] get NaN. ``workers`` threads
    solve blocks of nodes side by side (default :func:`default_workers`); the result does not depend
    on it.
    """
    pts, z, dist, idx, k, use = _neighbourhoods(x_m, y_m, values, targets_x, targets_y, neighbours, max_distance)
    n = dist.shape[0]
    est = np.full(n, np.nan)
    var = np.full(n, np.nan)
    c0 = float(model.var)  # C(0) of the smooth field (nugget excluded)
    diagonal = float(model.covariance(np.zeros(1))[0]) + float(model.nugget)
    first, second = np.triu_indices(k, 1)
    # K's entries as indices into [pair covariances..., diagonal value]: one gather builds every matrix
    gather = np.full((k, k), first.size)
    gather[first, second] = gather[second, first] = np.arange(first.size)

    def solve(start: int) -> None:
        rows = use[start:start + _BLOCK]
        m = rows.size
        nb = idx[rows]
        nx, ny = pts[nb, 0], pts[nb, 1]  # (m, k) neighbour coordinates
        dx = nx[:, first] - nx[:, second]
        dy = ny[:, first] - ny[:, second]
        dx *= dx
        dy *= dy
        dx += dy
        pairs = np.empty((m, first.size + 1))
        pairs[:, :-1] = model.covariance(np.sqrt(dx, out=dx))
        pairs[:, -1] = diagonal
        a = np.empty((m, k + 1, k + 1))
        a[:, :k, :k] = pairs[:, gather]
        a[:, :k, k] = 1.0
        a[:, k, :k] = 1.0
        a[:, k, k] = 0.0
        b = np.empty((m, k + 1))
        b[:, :k] = model.covariance(dist[rows])
        b[:, k] = 1.0
        sol = np.linalg.solve(a, b[..., None])[..., 0]
        lam, mu = sol[:, :k], sol[:, k]
        est[rows] = np.einsum("mk,mk->m", lam, z[nb])
        var[rows] = c0 - np.einsum("mk,mk->m", lam, b[:, :k]) - mu

    map_on(solve, range(0, use.size, _BLOCK), default_workers() if workers is None else max(1, int(workers)))
    return est, np.maximum(var, 0.0)


def _reference_krige_points(x_m, y_m, values, targets_x, targets_y, model: gs.CovModel, neighbours: int,
                            max_distance: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """:func:`krige_points` written directly: every entry of every system, one block at a time."""
    pts, z, dist, idx, k, use = _neighbourhoods(x_m, y_m, values, targets_x, targets_y, neighbours, max_distance)
    est = np.full(dist.shape[0], np.nan)
    var = np.full(dist.shape[0], np.nan)
    c0 = float(model.var)
    nugget = float(model.nugget)
    eye = np.eye(k)
    for start in range(0, use.size, _REFERENCE_BLOCK):
        rows = use[start:start + _REFERENCE_BLOCK]
        nx, ny = pts[idx[rows], 0], pts[idx[rows], 1]
        dij = np.hypot(nx[:, :, None] - nx[:, None, :], ny[:, :, None] - ny[:, None, :])
        a = np.ones((rows.size, k + 1, k + 1))
        a[:, :k, :k] = model.covariance(dij) + nugget * eye
        a[:, k, k] = 0.0
        b = np.ones((rows.size, k + 1))
        b[:, :k] = model.covariance(dist[rows])
        sol = np.linalg.solve(a, b[..., None])[..., 0]
        lam, mu = sol[:, :k], sol[:, k]
        est[rows] = np.einsum("mk,mk->m", lam, z[idx[rows]])
        var[rows] = c0 - np.einsum("mk,mk->m", lam, b[:, :k]) - mu
    return est, np.maximum(var, 0.0)


def idw_points(x_m, y_m, values, targets_x, targets_y, power: float, neighbours: int,
               max_distance: float = np.inf) -> np.ndarray:
    """Inverse-distance weighting over the ``neighbours`` nearest samples (exact at sample points)."""
    pts = np.column_stack([np.asarray(x_m, float), np.asarray(y_m, float)])
    z = np.asarray(values, float)
    tgt = np.column_stack([np.asarray(targets_x, float).ravel(), np.asarray(targets_y, float).ravel()])
    k = int(min(neighbours, z.size))
    dist, idx = cKDTree(pts).query(tgt, k=k)
    dist, idx = dist.reshape(len(tgt), k), idx.reshape(len(tgt), k)
    with np.errstate(divide="ignore"):
        w = 1.0 / dist**power
    hit = np.isinf(w)
    w = np.where(hit.any(axis=1, keepdims=True), hit.astype(float), w)  # a sample on the node wins
    out = np.sum(w * z[idx], axis=1) / np.sum(w, axis=1)
    out[dist[:, 0] > max_distance] = np.nan
    return out


@dataclass(frozen=True)
class MapGrid:
    """A gridded map. Arrays are ``(ny, nx)`` with row 0 at the *north* edge (GeoTIFF order).

    ``x_m`` / ``y_m`` are cell-centre coordinates (``y_m`` descending); ``resolution_m`` the cell size.
    """

    x_m: np.ndarray
    y_m: np.ndarray
    resolution_m: float
    value: np.ndarray
    variance: np.ndarray
    method: str  # "ordinary kriging" or "idw"
    variogram: Variogram | None
    warnings: tuple[str, ...] = ()

    def sample(self, x, y) -> np.ndarray:
        """Value of the cell containing each point (NaN outside the grid)."""
        ix = np.floor((np.asarray(x, float) - (self.x_m[0] - self.resolution_m / 2)) / self.resolution_m)
        iy = np.floor(((self.y_m[0] + self.resolution_m / 2) - np.asarray(y, float)) / self.resolution_m)
        ok = (ix >= 0) & (ix < self.x_m.size) & (iy >= 0) & (iy < self.y_m.size)
        out = np.full(np.shape(ix), np.nan)
        out[ok] = self.value[iy[ok].astype(int), ix[ok].astype(int)]
        return out


def grid_axes(x_min: float, x_max: float, y_min: float, y_max: float, resolution_m: float):
    """Cell-centre axes covering the box, snapped to multiples of the resolution; y descending."""
    x0 = np.floor(x_min / resolution_m) * resolution_m
    y1 = np.ceil(y_max / resolution_m) * resolution_m
    nx = max(1, int(np.ceil((x_max - x0) / resolution_m)))
    ny = max(1, int(np.ceil((y1 - y_min) / resolution_m)))
    return x0 + (np.arange(nx) + 0.5) * resolution_m, y1 - (np.arange(ny) + 0.5) * resolution_m


def krige_grid(x_m, y_m, values, resolution_m: float, params: KrigingParams, *, bounds=None,
               seed: int = 0, variogram: Variogram | None = None) -> MapGrid:
    """Map point values to a grid of ``resolution_m`` cells over ``bounds`` (default the samples' box).

    ``bounds`` is ``(x_min, y_min, x_max, y_max)`` in metres. Ordinary kriging with a fitted (or given)
    variogram; IDW with a warning below ``params.idw_min_points`` samples.
    """
    x, y, z = (np.asarray(a, float).ravel() for a in (x_m, y_m, values))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    x, y, z = x[ok], y[ok], z[ok]
    if z.size == 0:
        raise DataError("nothing to map: no valid samples")
    if not resolution_m > 0:
        raise DataError(f"map resolution must be > 0 m, got {resolution_m:g}")
    b = bounds or (x.min(), y.min(), x.max(), y.max())
    gx, gy = grid_axes(b[0], b[2], b[1], b[3], resolution_m)
    xx, yy = np.meshgrid(gx, gy)
    warnings: list[str] = []
    if z.size < params.idw_min_points:
        warnings.append(f"only {z.size} samples (< {params.idw_min_points}): inverse-distance weighting, "
                        "no kriging variance")
        val = idw_points(x, y, z, xx, yy, params.idw_power, params.neighbours, params.max_extrapolation)
        return MapGrid(gx, gy, resolution_m, val.reshape(xx.shape), np.full(xx.shape, np.nan), "idw", None,
                       tuple(warnings))
    vario = variogram or fit_variogram(x, y, z, params, seed=seed)
    est, var = krige_points(x, y, z, xx, yy, vario.model, params.neighbours, params.max_extrapolation)
    return MapGrid(gx, gy, resolution_m, est.reshape(xx.shape), var.reshape(xx.shape), "ordinary kriging",
                   vario, tuple(warnings))
