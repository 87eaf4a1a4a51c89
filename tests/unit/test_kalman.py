"""Constant-acceleration Kalman filter: closed forms, accuracy bounds, consistency.

Bounds are stated here and in docs/tracks.md; all randomness is seeded.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from scipy.stats import chi2

from apf_mav.estimation import EstimationConfig, Measurement, TrackTable, kalman

pytestmark = pytest.mark.unit

T0 = 1_000_000.0  # an arbitrary epoch; stamps are absolute seconds


def ca_truth(p0, v0, a0, t):
    """Closed form q(t) = q0 + v0 t + a t^2 / 2, v(t) = v0 + a t, a(t) = a."""
    p0, v0, a0 = (np.asarray(x, dtype=float) for x in (p0, v0, a0))
    return p0 + v0 * t + 0.5 * a0 * t * t, v0 + a0 * t, a0


def feed(table, tt, positions, std, role="goal", track_id="a"):
    for t, p in zip(tt, positions, strict=True):
        ok, reason = table.ingest(Measurement(track_id, role, T0 + t, np.asarray(p, float),
                                              pos_std_m=std), T0 + t)
        assert ok, reason


# ------------------------------------------------------------ closed forms
@pytest.mark.parametrize("dt", [0.0, 0.01, 0.05, 0.3, 1.7])
def test_process_noise_batch_equals_filterpy(dt):
    q_batch = kalman.process_noise_batch(np.array([dt]), 0.7)[0]
    q_ref = Q_continuous_white_noise(dim=3, dt=dt, spectral_density=0.7)
    np.testing.assert_allclose(q_batch, q_ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("ndim", [2, 3])
@pytest.mark.parametrize("dt", [0.0, 0.02, 0.4])
def test_process_noise_equals_filterpy_block_diagonal(ndim, dt):
    np.testing.assert_allclose(kalman.process_noise(dt, ndim, 1.3),
                               Q_continuous_white_noise(3, dt, 1.3, block_size=ndim),
                               rtol=1e-12, atol=1e-15)


def _random_axes(rng, m, ndim):
    """m random per-axis states (m, ndim, 3) with SPD shared blocks (m, 3, 3)."""
    x = rng.normal(size=(m, ndim, 3))
    a = rng.normal(size=(m, 3, 3))
    return x, a @ np.swapaxes(a, 1, 2) + np.eye(3)


@pytest.mark.parametrize("ndim", [2, 3])
def test_predict_equals_filterpy_predict(ndim):
    rng = np.random.default_rng(1)
    x, p = _random_axes(rng, 7, ndim)
    dts = rng.uniform(0.0, 2.0, 7)
    xs, ps = kalman.predict(x, p, dts, 0.3)
    xm = kalman.predict_mean(x, dts)
    var = kalman.predict_position_variance(p, dts, 0.3)
    for i in range(7):
        x_full, p_full = kalman.to_full(x[i], p[i])
        x_ref, p_ref = kf_predict(x_full, p_full, kalman.transition(dts[i], ndim),
                                  Q_continuous_white_noise(3, dts[i], 0.3, block_size=ndim))
        got_x, got_p = kalman.to_full(xs[i], ps[i])
        np.testing.assert_allclose(got_x, x_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got_p, p_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(kalman.to_full(xm[i], ps[i])[0], x_ref, rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(var[i], p_ref[0, 0], rtol=1e-12)


@pytest.mark.parametrize(("ndim", "derivatives"), [(2, (0,)), (3, (0,)), (3, (0, 1)),
                                                   (2, (0, 2)), (2, (0, 1, 2)),
                                                   (3, (0, 1, 2))])
def test_update_equals_filterpy_update_and_gate_distance(ndim, derivatives):
    """The per-axis batched update equals filterpy's update on the full matrices, and its
    d^2 equals the full-state Mahalanobis distance y' S^-1 y."""
    rng = np.random.default_rng(7)
    m, k = 5, len(derivatives)
    x, p = _random_axes(rng, m, ndim)
    z = rng.normal(size=(m, ndim, k))
    r_var = rng.uniform(0.01, 1.0, (m, k))
    x_new, p_new, d2 = kalman.update(x, p, z, r_var, derivatives)
    h = kalman.measurement_matrix(ndim, derivatives)
    for i in range(m):
        x_full, p_full = kalman.to_full(x[i], p[i])
        z_full = z[i].T.reshape(-1)                      # rows by derivative, then axis
        r_full = np.diag(np.repeat(r_var[i], ndim))
        x_ref, p_ref = kf_update(x_full, p_full, z_full, r_full, h)
        got_x, got_p = kalman.to_full(x_new[i], p_new[i])
        np.testing.assert_allclose(got_x, x_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(got_p, p_ref, rtol=1e-10, atol=1e-12)
        y = z_full - h @ x_full
        d2_ref = y @ np.linalg.solve(h @ p_full @ h.T + r_full, y)
        assert d2[i] == pytest.approx(d2_ref, rel=1e-10)


@pytest.mark.parametrize("ndim", [2, 3])
def test_table_follows_filterpy_kalmanfilter_step_for_step(ndim):
    """A track fed position (+ sometimes velocity) measurements at irregular intervals
    holds exactly the state of filterpy's KalmanFilter given the same F, Q, H, R."""
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(5)
    cfg = EstimationConfig(ndim=ndim, gate_probability=0.999999)
    table = TrackTable(cfg)
    t, n = T0, ndim
    z0 = rng.normal(size=3)
    table.ingest(Measurement("a", "goal", t, z0, pos_std_m=0.2), t)
    kf = KalmanFilter(dim_x=3 * n, dim_z=n)
    kf.x, kf.P = kalman.to_full(np.c_[z0[:n], np.zeros(n), np.zeros(n)],
                                np.diag([0.04, cfg.init_vel_std_m_s**2,
                                         cfg.init_acc_std_m_s2**2]))
    for k in range(40):
        dt = float(rng.uniform(0.01, 0.2))
        t += dt
        pos = z0 + 0.5 * k * np.array([1.0, -0.5, 0.2]) * 0.1 + rng.normal(0, 0.2, 3)
        vel = np.array([0.5, -0.25, 0.1]) if k % 3 == 0 else None
        ok, reason = table.ingest(Measurement("a", "goal", t, pos, vel, pos_std_m=0.2,
                                              vel_std_m_s=0.3), t)
        assert ok, reason
        kf.F = kalman.transition(dt, n)
        kf.Q = Q_continuous_white_noise(3, dt, cfg.jerk_psd_m2_s5, block_size=n)
        kf.predict()
        derivs = (0,) if vel is None else (0, 1)
        h = kalman.measurement_matrix(n, derivs)
        z = pos[:n] if vel is None else np.r_[pos[:n], vel[:n]]
        r = np.diag(np.repeat([0.04, 0.09][:len(derivs)], n))
        kf.update(z, R=r, H=h)
        x_full, p_full = table.track_state((None, "goal", "a"))
        np.testing.assert_allclose(x_full, kf.x.reshape(-1), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(p_full, kf.P, rtol=1e-7, atol=1e-10)  # round-off only


def test_gate_quantiles_equal_scipy():
    """The gate's chi-square quantiles (no scipy at run time) equal scipy's."""
    from apf_mav.estimation.chi2 import quantile, survival

    for dof in range(1, 13):
        for p in (0.6, 0.9, 0.95, 0.99, 0.9999, 0.999999):
            assert quantile(p, dof) == pytest.approx(chi2.ppf(p, dof), rel=1e-10)
        for x in (0.05, 1.0, 7.5, 30.0):
            assert survival(x, dof) == pytest.approx(chi2.sf(x, dof), rel=1e-10, abs=1e-300)
    with pytest.raises(ValueError, match="probability"):
        quantile(1.0, 2)


def test_prediction_composes_over_split_intervals():
    """Exact discretisation: predicting 0.3 s then 0.9 s equals predicting 1.2 s."""
    x = np.array([[[1.0, 2.0, 0.5], [-1.0, 0.3, -0.2]]])
    p = np.diag([0.1, 0.2, 0.3])[None]
    x1, p1 = kalman.predict(x, p, np.array([0.3]), 0.8)
    x2, p2 = kalman.predict(x1, p1, np.array([0.9]), 0.8)
    x3, p3 = kalman.predict(x, p, np.array([1.2]), 0.8)
    np.testing.assert_allclose(x2, x3, rtol=1e-12)
    np.testing.assert_allclose(p2, p3, rtol=1e-10)


@pytest.mark.parametrize("horizon_s", [0.0, 0.25, 1.0, 3.7])
def test_predict_to_time_is_the_closed_form_from_a_full_state(horizon_s):
    """A track started from an exact (p, v, a) predicts q0 + v0 t + a t^2/2 exactly."""
    p0, v0, a0 = [1.0, -2.0, -3.0], [2.0, 0.5, -0.1], [0.4, -0.3, 0.05]
    table = TrackTable(EstimationConfig(ndim=3, delete_after_s=10.0))
    table.ingest(Measurement("g", "goal", T0, np.array(p0), np.array(v0), np.array(a0),
                             pos_std_m=0.1, vel_std_m_s=0.1), T0)
    est = table.estimates(T0 + horizon_s)[0]
    p, v, a = ca_truth(p0, v0, a0, horizon_s)
    np.testing.assert_allclose(est.pos_ned_m, p, atol=1e-12)
    np.testing.assert_allclose(est.vel_ned_m_s, v, atol=1e-12)
    np.testing.assert_allclose(est.acc_ned_m_s2, a, atol=1e-12)
    assert est.age_s == pytest.approx(horizon_s)


@pytest.mark.parametrize("ndim", [2, 3])
def test_noise_free_positions_converge_to_the_closed_form(ndim):
    """200 exact position samples at 20 Hz (no velocity given): prediction 1.5 s ahead
    matches the closed form to 1e-6 in position, velocity and acceleration."""
    p0, v0, a0 = [1.0, 2.0, -3.0], [2.0, -1.0, 0.5], [0.5, -0.3, 0.2]
    tt = np.arange(200) * 0.05
    table = TrackTable(EstimationConfig(ndim=ndim))
    feed(table, tt, [ca_truth(p0, v0, a0, t)[0] for t in tt], std=0.1)
    t_query = tt[-1] + 1.5
    est = table.estimates(T0 + t_query)[0]
    p, v, a = ca_truth(p0, v0, a0, t_query)
    n = ndim
    np.testing.assert_allclose(est.pos_ned_m[:n], p[:n], atol=1e-6)
    np.testing.assert_allclose(est.vel_ned_m_s[:n], v[:n], atol=1e-6)
    np.testing.assert_allclose(est.acc_ned_m_s2[:n], a[:n], atol=1e-6)
    # the query does not change the filter: asking again, earlier, gives the same answer
    again = table.estimates(T0 + tt[-1])[0]
    np.testing.assert_allclose(again.pos_ned_m[:n], ca_truth(p0, v0, a0, tt[-1])[0][:n],
                               atol=1e-6)


# ------------------------------------------------------------ noisy accuracy
POS_STD = 0.1       # m, 1 sigma per axis
RATE_HZ = 20.0
N_SAMPLES = 300     # 15 s
SETTLE = 100        # RMSE counted from sample 100 (after 5 s)
VEL_RMSE_BOUND = 0.25  # m/s  (measured 0.207 over 20 seeds, default q = 0.5)
ACC_RMSE_BOUND = 0.45  # m/s^2 (measured 0.319)


def _noisy_ca_errors(seed, cfg, a_of_t=None):
    rng = np.random.default_rng(seed)
    p0, v0 = np.array([1.0, 2.0, 0.0]), np.array([2.0, -1.0, 0.0])
    a_const = np.array([0.5, -0.3, 0.0])
    dt = 1.0 / RATE_HZ
    table = TrackTable(cfg)
    p, v = p0.copy(), v0.copy()
    vel_err, acc_err = [], []
    for k in range(N_SAMPLES):
        a = a_const if a_of_t is None else a_of_t(k * dt)
        if k:  # exact integration of piecewise-constant acceleration
            p = p + v * dt + 0.5 * a * dt * dt
            v = v + a * dt
        z = p + np.r_[rng.normal(0.0, POS_STD, 2), 0.0]
        ok, reason = table.ingest(Measurement("a", "goal", T0 + k * dt, z, pos_std_m=POS_STD),
                                  T0 + k * dt)
        assert ok, reason
        est = table.estimates(T0 + k * dt)[0]
        vel_err.append(np.linalg.norm(est.vel_ned_m_s[:2] - v[:2]))
        acc_err.append(np.linalg.norm(est.acc_ned_m_s2[:2] - a[:2]))
    return np.array(vel_err), np.array(acc_err), table


def test_noisy_constant_acceleration_rmse_below_bounds():
    cfg = EstimationConfig(ndim=2)
    vel, acc = [], []
    for seed in range(20):
        ve, ae, _ = _noisy_ca_errors(seed, cfg)
        vel.append(ve[SETTLE:])
        acc.append(ae[SETTLE:])
    vel_rmse = float(np.sqrt(np.mean(np.square(vel))))
    acc_rmse = float(np.sqrt(np.mean(np.square(acc))))
    print(f"velocity RMSE {vel_rmse:.3f} m/s, acceleration RMSE {acc_rmse:.3f} m/s^2")
    assert vel_rmse < VEL_RMSE_BOUND
    assert acc_rmse < ACC_RMSE_BOUND


def test_acceleration_step_reconverges():
    """Acceleration steps from (0.5, -0.3) to (-1.5, 1.0) m/s^2 at t = 5 s: the error
    jumps above 1.5 m/s^2; from 2.5 s after the step on, the acceleration RMSE is under
    0.6 m/s^2 (measured 0.31-0.37, the steady-state level) and no sample exceeds 0.9;
    no measurement is gated out."""
    step_t = 5.0

    def accel(t):
        return np.array([0.5, -0.3, 0.0]) if t < step_t else np.array([-1.5, 1.0, 0.0])

    for seed in range(5):
        _, ae, table = _noisy_ca_errors(seed, EstimationConfig(ndim=2), accel)
        k_step = int(step_t * RATE_HZ)
        assert ae[k_step] > 1.5  # the step is seen as an error first
        k_back = k_step + int(2.5 * RATE_HZ)
        assert np.max(ae[k_back:]) < 0.6 * 1.5, (seed, np.max(ae[k_back:]))
        assert np.sqrt(np.mean(ae[k_back:] ** 2)) < 0.6
        assert table.counters["rejected_gate"] == 0


def test_monte_carlo_nees_is_consistent():
    """100 runs of a target driven by the model's own white jerk: the average NEES of the
    6-state (2-D) estimate lies in its 95% chi-square interval at >= 90% of the steps
    (95% expected), and the grand average lies in the same interval."""
    runs, steps, ndim, q, std, dt = 100, 120, 2, 0.5, 0.2, 0.05
    cfg = EstimationConfig(ndim=ndim, jerk_psd_m2_s5=q, init_vel_std_m_s=2.0,
                           init_acc_std_m_s2=1.0)
    rng = np.random.default_rng(42)
    f = kalman.transition(dt, ndim)
    qm = kalman.process_noise(dt, ndim, q)
    lq = np.linalg.cholesky(qm)
    nees = np.zeros((runs, steps))
    for r in range(runs):
        x = np.zeros(3 * ndim)
        x[0::3] = rng.normal(0.0, 10.0, ndim)
        x[1::3] = rng.normal(0.0, cfg.init_vel_std_m_s, ndim)  # truth drawn from the prior
        x[2::3] = rng.normal(0.0, cfg.init_acc_std_m_s2, ndim)
        table = TrackTable(cfg)
        for k in range(steps):
            if k:
                x = f @ x + lq @ rng.normal(size=3 * ndim)
            z = np.r_[x[0::3] + rng.normal(0.0, std, ndim), 0.0]
            table.ingest(Measurement("a", "goal", T0 + k * dt, z, pos_std_m=std), T0 + k * dt)
            x_est, p_est = table.track_state((None, "goal", "a"))
            err = x_est - x
            nees[r, k] = err @ np.linalg.solve(p_est, err)
    d = 3 * ndim
    lo, hi = chi2.ppf([0.025, 0.975], runs * d) / runs
    anees = nees.mean(axis=0)
    inside = np.mean((anees >= lo) & (anees <= hi))
    print(f"ANEES {anees.mean():.2f} (dof {d}), 95% interval [{lo:.2f}, {hi:.2f}], "
          f"{inside:.0%} of steps inside")
    assert inside >= 0.90
    assert lo <= anees.mean() <= hi


# --------------------------------------------------------- outliers, disorder
def _straight_line(k):
    t = k * 0.05
    return t, np.array([1.0 + 2.0 * t, -0.5 * t, 0.0])


def test_wild_outlier_is_gated_out_and_does_not_move_the_estimate():
    rng = np.random.default_rng(3)
    table = TrackTable(EstimationConfig(ndim=2))
    for k in range(60):
        t, p = _straight_line(k)
        table.ingest(Measurement("a", "goal", T0 + t, p + np.r_[rng.normal(0, 0.1, 2), 0],
                                 pos_std_m=0.1), T0 + t)
    before = table.estimates(T0 + 3.0)[0]
    t, p = _straight_line(60)
    ok, reason = table.ingest(Measurement("a", "goal", T0 + t, p + np.array([50.0, -30.0, 0]),
                                          pos_std_m=0.1), T0 + t)
    assert not ok and reason is not None and reason.startswith("outside the gate")
    assert table.counters["rejected_gate"] == 1
    after = table.estimates(T0 + 3.0)[0]
    np.testing.assert_array_equal(after.pos_ned_m, before.pos_ned_m)
    np.testing.assert_array_equal(after.vel_ned_m_s, before.vel_ned_m_s)


def test_out_of_order_and_duplicates_do_not_corrupt_the_estimate():
    """A stream with late and repeated measurements gives exactly the estimate of the
    in-order stream without them; each is counted."""
    rng = np.random.default_rng(4)
    ms = []
    for k in range(80):
        t, p = _straight_line(k)
        ms.append(Measurement("a", "goal", T0 + t, p + np.r_[rng.normal(0, 0.1, 2), 0],
                              pos_std_m=0.1))
    disordered = []
    late, dups = 0, 0
    for k, m in enumerate(ms):
        disordered.append(m)
        if k % 7 == 3:
            disordered.append(m)  # duplicate
            dups += 1
        if k % 11 == 5 and k > 2:
            disordered.append(ms[k - 2])  # arrives late, behind a newer one
            late += 1
    clean, messy = TrackTable(EstimationConfig(ndim=2)), TrackTable(EstimationConfig(ndim=2))
    for m in ms:
        clean.ingest(m, m.stamp_s)
    for m in disordered:
        messy.ingest(m, m.stamp_s)
    assert messy.counters["dropped_duplicate"] == dups
    assert messy.counters["dropped_old"] == late
    assert messy.counters["accepted"] == len(ms)
    a, b = clean.estimates(T0 + 4.0)[0], messy.estimates(T0 + 4.0)[0]
    np.testing.assert_array_equal(a.pos_ned_m, b.pos_ned_m)
    np.testing.assert_array_equal(a.vel_ned_m_s, b.vel_ned_m_s)
    np.testing.assert_array_equal(a.acc_ned_m_s2, b.acc_ned_m_s2)
    np.testing.assert_array_equal(a.pos_cov, b.pos_cov)


@pytest.mark.parametrize("derivatives", [(0,), (0, 1), (0, 2), (0, 1, 2)])
def test_single_track_float_path_gives_the_batch_paths_bits(derivatives):
    """The table's one-measurement path (plain floats) and its batch path (numpy) run the
    same operations in the same order: identical bits, so results never depend on how
    measurements were batched."""
    rng = np.random.default_rng(9)
    k = len(derivatives)
    for trial in range(200):
        n = 2 + trial % 2
        x, p = _random_axes(rng, 1, n)
        dt = float(rng.uniform(-0.1, 1.0))
        z, r = rng.normal(size=(1, n, k)), rng.uniform(0.01, 1.0, (1, k))
        xp, pp = kalman.predict(x, p, np.array([dt]), 0.7)
        xb, pb, d2b = kalman.update(xp, pp, z, r, derivatives)
        xs, ps, d2s = kalman.predict_update(x[0].tolist(), p[0].tolist(), dt, z[0].tolist(),
                                            r[0].tolist(), derivatives, 0.7)
        np.testing.assert_array_equal(xb[0], xs)
        np.testing.assert_array_equal(pb[0], ps)
        assert d2b[0] == d2s
