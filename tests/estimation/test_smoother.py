"""The fixed-lag smoother against closed forms: the Gaussian conditioning on the record, the random
walk's two-sided steady state, and its variance never above the filter's."""

import numpy as np
import pytest

from subsoil.errors import DataError
from subsoil.estimation.kalman import TineEstimator
from subsoil.estimation.model import Row, TineModel
from subsoil.estimation.smoother import FixedLagSmoother, lag_samples, smooth


def small_model(A, Gw, W, P0, rows: dict, depth_row, B=None, setpoint=0.0) -> TineModel:
    """A hand-made model (no machine): free hitch bounds, ``rows`` sensor -> (c, r)."""
    n = len(A)
    A = np.asarray(A, float)
    k = min(2, n)
    return TineModel(A=A, B=np.zeros(n) if B is None else np.asarray(B, float), Gw=np.asarray(Gw, float),
                     W=np.asarray(W, float), P0=np.asarray(P0, float),
                     rows={name: (Row(name, np.asarray(c, float), 0.0, float(r)),) for name, (c, r) in rows.items()},
                     depth_row=np.asarray(depth_row, float), tool_row=np.zeros(n), dynamic=np.arange(n),
                     ground=slice(0, 1), dx=0.1, dt=0.1, speed=1.0, setpoint=setpoint, v_nominal=0.0,
                     hitch_bounds=(np.full(k, -np.inf), np.full(k, np.inf)), sensors=tuple(rows))


def conditioned(model: TineModel, y: dict, u: np.ndarray, upto: int):
    """E and var of every sample's depth given the readings of samples 0..upto, by conditioning the
    joint Gaussian of the whole record (the closed form any smoother must reach)."""
    A, B, Q = model.A, model.B, model.process_covariance()
    N, n = len(u), model.n
    mean = np.zeros((N, n))
    cov = np.zeros((N * n, N * n))
    cov[:n, :n] = model.P0
    for k in range(1, N):
        mean[k] = A @ mean[k - 1] + B * u[k - 1]
        prev = cov[(k - 1) * n:k * n, :k * n]
        cov[k * n:(k + 1) * n, :k * n] = A @ prev
        cov[:k * n, k * n:(k + 1) * n] = (A @ prev).T
        cov[k * n:(k + 1) * n, k * n:(k + 1) * n] = A @ cov[(k - 1) * n:k * n, (k - 1) * n:k * n] @ A.T + Q
    H, Rv, obs = [], [], []
    for k in range(upto + 1):
        for name, (row,) in model.rows.items():
            h = np.zeros(N * n)
            h[k * n:(k + 1) * n] = row.c
            H.append(h)
            Rv.append(row.r)
            obs.append(y[name][k])
    H, obs = np.array(H), np.array(obs)
    D = np.kron(np.eye(N), model.depth_row[None, :])
    S = H @ cov @ H.T + np.diag(Rv)
    gain = D @ cov @ H.T @ np.linalg.inv(S)
    m = D @ mean.ravel() + gain @ (obs - H @ mean.ravel())
    v = np.diag(D @ cov @ D.T - gain @ H @ cov @ D.T)
    return m + model.setpoint, v


def record(model: TineModel, N: int, rng):
    """Readings drawn from the model itself, with random commands."""
    n = model.n
    x = rng.multivariate_normal(np.zeros(n), model.P0)
    u = rng.normal(0.0, 1.0, N)
    Q = model.process_covariance()
    y = {name: [] for name in model.rows}
    for k in range(N):
        for name, (row,) in model.rows.items():
            y[name].append(row.c @ x + rng.normal(0.0, np.sqrt(row.r)))
        x = model.A @ x + model.B * u[k] + rng.multivariate_normal(np.zeros(n), Q)
    return {k: np.array(v) for k, v in y.items()}, u


def readings_of(y: dict):
    N = len(next(iter(y.values())))
    return [{name: np.array([v[k]]) for name, v in y.items()} for k in range(N)]


def two_state():
    # a damped oscillator read by two sensors, its depth a mix of both states
    A = [[0.95, 0.2], [-0.3, 0.85]]
    return small_model(A, Gw=np.eye(2), W=np.diag([0.02, 0.05]), P0=np.diag([0.5, 0.2]),
                       rows={"wheel": ([1.0, 0.0], 0.1), "hitch": ([0.3, 1.0], 0.4)},
                       depth_row=[1.0, -0.5], B=[0.1, 0.05], setpoint=0.15)


@pytest.mark.parametrize("lag", [0, 3, 40])
def test_two_state_fixed_lag_equals_gaussian_conditioning(lag):
    """Sample k's smoothed depth is E[d_k | readings 0..k+lag] (the record's end: all of them)."""
    model = two_state()
    N = 25
    y, u = record(model, N, np.random.default_rng(3))
    out = smooth(model, readings_of(y), u, lag)
    for k in range(N):
        m, v = conditioned(model, y, u, min(N - 1, k + lag))
        assert out.depth_m[0, k] == pytest.approx(m[k], abs=1e-10)
        assert out.variance_m2[k] == pytest.approx(v[k], rel=1e-9)
        mf, vf = conditioned(model, y, u, k)
        assert out.filtered_m[0, k] == pytest.approx(mf[k], abs=1e-10)
        assert out.filtered_variance_m2[k] == pytest.approx(vf[k], rel=1e-9)


def rts(model: TineModel, y: dict, u):
    """The Rauch-Tung-Striebel recursion written out (x^s_k = x^_k + J_k (x^s_k+1 - x^-_k+1))."""
    A, B, Q = model.A, model.B, model.process_covariance()
    (row,), = model.rows.values()
    x, P = np.zeros(model.n), model.P0.copy()
    xf, Pf, xp, Pp = [], [], [], []
    for k, yk in enumerate(next(iter(y.values()))):
        s = row.c @ P @ row.c + row.r
        K = P @ row.c / s
        x, P = x + K * (yk - row.c @ x), P - np.outer(K, row.c @ P)
        xf.append(x), Pf.append(P)
        x, P = A @ x + B * u[k], A @ P @ A.T + Q
        xp.append(x), Pp.append(P)
    xs, Ps = [xf[-1]], [Pf[-1]]
    for k in range(len(xf) - 2, -1, -1):
        J = Pf[k] @ A.T @ np.linalg.inv(Pp[k])
        xs.insert(0, xf[k] + J @ (xs[0] - xp[k]))
        Ps.insert(0, Pf[k] + J @ (Ps[0] - Pp[k]) @ J.T)
    r = model.depth_row
    return np.array([r @ v for v in xs]) + model.setpoint, np.array([r @ p @ r for p in Ps])


def test_long_lag_is_the_rts_smoother():
    """With a lag beyond the record the fixed-lag smoother is the fixed-interval (RTS) one."""
    model = small_model([[0.9, 0.1], [0.0, 0.7]], Gw=np.eye(2), W=np.diag([0.01, 0.04]), P0=np.eye(2),
                        rows={"wheel": ([1.0, 1.0], 0.05)}, depth_row=[0.0, 1.0], B=[0.0, 1.0])
    y, u = record(model, 60, np.random.default_rng(11))
    out = smooth(model, readings_of(y), u, 60)
    m, v = rts(model, y, u)
    np.testing.assert_allclose(out.depth_m[0], m, atol=1e-11)
    np.testing.assert_allclose(out.variance_m2, v, rtol=1e-9)


def test_random_walk_reaches_the_two_sided_steady_state():
    """A random walk (step variance q) read with white noise (r): in the middle of a long record the
    smoothed variance is r / sqrt(1 + 4 r / q), the filtered ((q^2 + 4qr)^0.5 - q) / 2."""
    q, r = 0.3, 2.0
    model = small_model([[1.0]], Gw=[[1.0]], W=[[q]], P0=[[10.0]], rows={"wheel": ([1.0], r)}, depth_row=[1.0])
    N = 400
    y = {"wheel": np.random.default_rng(5).normal(size=N)}
    out = smooth(model, readings_of(y), np.zeros(N), 100)
    assert out.variance_m2[N // 2] == pytest.approx(r / np.sqrt(1 + 4 * r / q), rel=1e-9)
    assert out.filtered_variance_m2[N // 2] == pytest.approx((np.sqrt(q * q + 4 * q * r) - q) / 2, rel=1e-9)


def test_smoothed_variance_never_exceeds_filtered():
    model = two_state()
    y, u = record(model, 80, np.random.default_rng(8))
    for lag in (1, 5, 30):
        out = smooth(model, readings_of(y), u, lag)
        assert np.all(out.variance_m2 <= out.filtered_variance_m2 * (1 + 1e-12))
        assert np.all(out.variance_m2[:-lag] < out.filtered_variance_m2[:-lag])  # every later reading tells


def test_batch_fields_and_a_skipped_reading():
    """Fields of a batch are smoothed each with its own readings; a NaN reading is skipped for its field
    as the filter skips it, the batch's covariance then not taking the reading (that field's estimate is
    the one conditioned without it, the other field's pessimistic until the next reading)."""
    model = two_state()
    N = 20
    rng = np.random.default_rng(21)
    ys = [record(model, N, rng) for _ in range(2)]
    u = ys[0][1]
    ys = [y for y, _ in ys]
    readings = [{name: np.array([ys[0][name][k], ys[1][name][k]]) for name in model.rows} for k in range(N)]
    out = smooth(model, readings, u, 6)
    m, _ = conditioned(model, ys[0], u, N - 1 if 6 + 4 >= N else 4 + 6)
    assert out.depth_m[0, 4] == pytest.approx(m[4], abs=1e-10)
    # field 1's wheel reading at sample 7 is lost: field 1 smoothed in the batch is field 1 smoothed
    # alone without that reading, and field 0 shares the covariance that did not take it
    readings[7] = dict(readings[7], wheel=np.array([ys[0]["wheel"][7], np.nan]))
    lost = smooth(model, readings, u, 6)
    alone = smooth(model, [{name: v[1:] for name, v in r.items()} for r in readings], u, 6)
    np.testing.assert_allclose(lost.depth_m[1], alone.depth_m[0], rtol=0, atol=1e-12)
    assert lost.depth_m[1, 7] != pytest.approx(out.depth_m[1, 7], abs=1e-6)
    assert lost.depth_m[0, 7] != pytest.approx(out.depth_m[0, 7], abs=1e-9)


def test_filter_untouched_by_its_smoother():
    """Attaching the smoother changes nothing of the filter's estimates."""
    model = two_state()
    y, u = record(model, 30, np.random.default_rng(2))
    plain, watched = TineEstimator(model), TineEstimator(model)
    FixedLagSmoother(watched, 4)
    for reading, uk in zip(readings_of(y), u):
        for est in (plain, watched):
            est.update(reading)
            est.predict(uk)
        assert np.array_equal(plain.x, watched.x) and np.array_equal(plain.P, watched.P)


def test_bad_lag_and_record():
    model = two_state()
    with pytest.raises(DataError, match="lag must be >= 0 s"):
        lag_samples(-1.0, 0.1)
    assert lag_samples(2.0, 1 / 30) == 60
    with pytest.raises(DataError, match="whole number of samples"):
        FixedLagSmoother(TineEstimator(model), 2.5)
    with pytest.raises(DataError, match="3 samples of readings but 2 commands"):
        smooth(model, [{"wheel": np.zeros(1)}] * 3, np.zeros(2), 1)
