"""Calibration of the draught model against core samples: least squares, standard errors, k-fold CV.

Paired data: draught ``D`` [kN] logged where a core was taken, the working depth ``d`` [m], moisture
``w`` [%] and the core's dry bulk density ``rho`` [Mg m^-3]. The model is linear in its coefficients,
``D = X c`` with ``X`` the design matrix of the terms, so ordinary least squares gives::

    c_hat = argmin |D - X c|^2,      s^2 = |D - X c_hat|^2 / (n - p),      Cov(c_hat) = s^2 (X^T X)^-1

and the standard errors are the square roots of the diagonal of ``Cov(c_hat)``. The fit is reported
on the draught (R^2, RMSE in kN, as the regression is made), and, what matters for a map, on the bulk
density predicted by inverting the model: its RMSE and correlation r with the cores, in-sample and by
k-fold cross-validation (each fold predicted by a model fitted without it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

from ..errors import DataError
from .model import DraughtModel

__all__ = ["Calibration", "calibrate", "CORES_COLUMNS", "read_cores", "pair_cores"]


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate`. ``model`` carries the coefficients and their standard errors."""

    model: DraughtModel
    n: int
    r2_draught: float
    rmse_draught_kn: float
    rmse_bulk_density: float  # Mg m^-3, in-sample, by inversion
    r_bulk_density: float
    cv_rmse_bulk_density: float  # Mg m^-3, k-fold
    cv_r_bulk_density: float
    cv_rmse_draught_kn: float
    k_folds: int

    def to_dict(self) -> dict:
        return {"model": self.model.to_dict(), "n": self.n, "r2_draught": self.r2_draught,
                "rmse_draught_kn": self.rmse_draught_kn, "rmse_bulk_density_mg_m3": self.rmse_bulk_density,
                "r_bulk_density": self.r_bulk_density, "k_folds": self.k_folds,
                "cv_rmse_bulk_density_mg_m3": self.cv_rmse_bulk_density,
                "cv_r_bulk_density": self.cv_r_bulk_density, "cv_rmse_draught_kn": self.cv_rmse_draught_kn}


def _ols(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    coef, _res, rank, _sv = linalg.lstsq(x, y)
    if rank < x.shape[1]:
        raise DataError(f"calibration data cannot separate the {x.shape[1]} terms (design matrix rank {rank}); "
                        "vary depth, moisture and density more, or use fewer terms")
    return coef


def calibrate(template: DraughtModel, draught_kn, w_pct, depth_m, rho_core, *, k_folds: int = 5,
              rng: np.random.Generator | None = None) -> Calibration:
    """Fit the coefficients of ``template``'s terms to paired core data.

    Parameters
    ----------
    template : DraughtModel
        Supplies the terms; its coefficients are ignored.
    draught_kn, w_pct, depth_m, rho_core : array_like, shape (n,)
        Draught [kN], moisture [%], depth [m] and core dry bulk density [Mg m^-3].
    k_folds : int
        Folds of the cross-validation (2 <= k <= n).
    rng : numpy.random.Generator, optional
        Shuffles the samples into folds (default: a fixed order, folds of consecutive samples).
    """
    arrays = [np.asarray(a, float).ravel() for a in (draught_kn, w_pct, depth_m, rho_core)]
    if len({a.size for a in arrays}) != 1:
        raise DataError("calibration: draught, moisture, depth and core density must have the same length")
    good = np.all([np.isfinite(a) for a in arrays], axis=0)
    d_kn, w, depth, rho = (a[good] for a in arrays)
    n, p = d_kn.size, len(template.terms)
    if n <= p + 1:
        raise DataError(f"calibration: {n} complete samples for {p} coefficients; need at least {p + 2}")
    if not 2 <= int(k_folds) <= n:
        raise DataError(f"calibration: k_folds must be between 2 and the number of samples ({n}), got {k_folds}")
    x = template.design_matrix(rho, w, depth)
    coef = _ols(x, d_kn)
    resid = d_kn - x @ coef
    s2 = float(resid @ resid) / (n - p)
    cov = s2 * linalg.inv(x.T @ x)
    se = np.sqrt(np.diag(cov))
    model = template.with_coefficients(coef, source="calibrated", standard_errors=se)
    ss_tot = float(np.sum((d_kn - d_kn.mean()) ** 2))
    rho_hat = model.bulk_density(d_kn, w, depth)

    order = rng.permutation(n) if rng is not None else np.arange(n)
    folds = np.array_split(order, int(k_folds))
    cv_rho = np.empty(n)
    cv_d = np.empty(n)
    for test in folds:
        train = np.setdiff1d(order, test)
        c = _ols(x[train], d_kn[train])
        m = template.with_coefficients(c, source="calibrated")
        cv_rho[test] = m.bulk_density(d_kn[test], w[test], depth[test])
        cv_d[test] = x[test] @ c
    return Calibration(
        model=model, n=n,
        r2_draught=1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else float("nan"),
        rmse_draught_kn=float(np.sqrt(np.mean(resid**2))),
        rmse_bulk_density=float(np.sqrt(np.mean((rho_hat - rho) ** 2))),
        r_bulk_density=float(np.corrcoef(rho_hat, rho)[0, 1]),
        cv_rmse_bulk_density=float(np.sqrt(np.mean((cv_rho - rho) ** 2))),
        cv_r_bulk_density=float(np.corrcoef(cv_rho, rho)[0, 1]),
        cv_rmse_draught_kn=float(np.sqrt(np.mean((cv_d - d_kn) ** 2))),
        k_folds=int(k_folds),
    )


#: Columns of a cores CSV (one row per core taken in the tine's furrow, at its working depth).
CORES_COLUMNS = ("lat_deg", "lon_deg", "bulk_density_mg_m3")


def read_cores(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude, longitude [deg] and dry bulk density [Mg m^-3] of core samples from a CSV file."""
    from ..csvtable import read_table  # noqa: PLC0415

    header, rows = read_table(path, what="cores", columns=CORES_COLUMNS)
    if any(c not in header for c in CORES_COLUMNS):
        raise DataError(f"{path}: cores CSV needs columns {', '.join(CORES_COLUMNS)}")
    if not rows:
        raise DataError(f"{path}: cores CSV has a header but no cores")
    idx = [header.index(c) for c in CORES_COLUMNS]
    data = np.empty((len(rows), len(idx)))
    for k, (lineno, row) in enumerate(rows):
        try:
            data[k] = [float(row[i]) for i in idx]
        except (IndexError, ValueError):
            raise DataError(f"{path}: line {lineno} is not three numbers {','.join(CORES_COLUMNS)}") from None
        bad = [c for c, v in zip(CORES_COLUMNS, data[k]) if not np.isfinite(v)]
        if bad:
            raise DataError(f"{path}: line {lineno}: '{bad[0]}' is not a finite number")
    return data[:, 0], data[:, 1], data[:, 2]


def pair_cores(samples, lat_deg, lon_deg, rho_core, *, max_distance_m: float):
    """Pair each core with the nearest cleaned sample of a processed log (within ``max_distance_m``).

    Returns ``(draught_kn, moisture_pct, depth_m, rho_core, distance_m)`` of the paired cores: the
    draught and moisture logged there and the (sinkage-corrected) depth the samples were processed at.
    """
    from scipy.spatial import cKDTree  # noqa: PLC0415

    from .georef import to_utm  # noqa: PLC0415

    p = samples.points
    if not len(samples):
        raise DataError("no samples to pair the cores with")
    e, n = to_utm(lat_deg, lon_deg, samples.crs)
    dist, idx = cKDTree(np.column_stack([p["easting_m"], p["northing_m"]])).query(np.column_stack([e, n]))
    ok = dist <= max_distance_m
    if not ok.any():
        raise DataError(f"no core lies within {max_distance_m:g} m of a logged sample")
    i = idx[ok]
    return (p["draught_n"][i] / 1000.0, p["moisture_pct"][i], p["depth_used_m"][i], np.asarray(rho_core)[ok],
            dist[ok])
