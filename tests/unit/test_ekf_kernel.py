"""The compiled EKF step (imftc_observers.ekf_kernel) against its readable references.

* Prediction and Jacobian: bitwise equal to ekf.ekf_model (same operation order, no fastmath),
  so the readable model and the code that runs cannot drift apart.
* Covariance prediction and update: equal to a numpy transcription of paper eq. 36 (the
  filter as written before the kernel) to 1e-12 relative: numpy's 5x5 products go through
  OpenBLAS, whose blocked FMA summation differs from the kernel's ascending loops in the last
  bits only (a few ulp of entries of order 1e3 -> ~1e-13 relative).
"""
from __future__ import annotations

import numpy as np
import pytest

from imftc_observers import ekf_kernel as K
from imftc_observers.ekf import EKFParams, ExtendedKalmanFilter, ekf_model
from imftc_common.motor_params import MotorParams

MOTOR = MotorParams()
TS = 200e-6


def _consts(c, p=EKFParams(), Ts=TS, hold=False):
    kc = np.zeros(K.CONST_LEN)
    kc[K.C_H] = Ts
    kc[K.C_HH6] = Ts * Ts / 6.0
    kc[K.C_HHH24] = Ts * Ts * Ts / 24.0
    kc[K.C_A1], kc[K.C_A3], kc[K.C_A4], kc[K.C_A5] = c.a1, c.a3, c.a4, c.a5
    kc[K.C_G], kc[K.C_P] = c.g, float(c.p)
    kc[K.C_R1], kc[K.C_R2] = p.r
    kc[K.C_PHIMIN2] = p.phi_min ** 2
    kc[K.C_KT] = c.k_T
    kc[K.C_PREGEN] = 1.0 if p.r_hold_regen else np.inf
    kc[K.C_HOLD] = 1.0 if hold else 0.0
    kc[K.C_RMIN], kc[K.C_RMAX] = p.r_factor_min, p.r_factor_max
    return kc


def _random_case(rng):
    x = [rng.normal(0, 5), rng.normal(0, 5), rng.normal(0, 0.8), rng.normal(0, 0.8),
         rng.normal(0, 150)]
    u = rng.normal(0, 300, 2)
    d = rng.normal(0, 50, 2)
    return x, u, d


@pytest.mark.parametrize('factor', [1.0, 0.7, 1.5])
def test_prediction_and_jacobian_bitwise_equal_ekf_model(factor):
    rng = np.random.default_rng(11)
    c = MOTOR.coefficients(factor, factor)
    kc = _consts(c)
    for _ in range(300):
        x, u, d = _random_case(rng)
        xn, M, (di, dp) = ekf_model(c, TS, x, u[0], u[1], d[0], d[1])
        F = np.eye(5)
        out = np.zeros(K.OUT_LEN)
        K.ekf_step(np.array(x), np.eye(5), np.zeros((5, 5)), kc, 0.0, 0.0, u[0], u[1],
                   d[0], d[1], F, np.empty((5, 5)), out)
        assert (out[K.O_I1R], out[K.O_I1I], out[K.O_P1R], out[K.O_P1I]) == tuple(xn[:4])
        M11, M12, M21, M22 = M
        want = [[M11.real, -M11.imag, M12.real, -M12.imag, di.real],
                [M11.imag, M11.real, M12.imag, M12.real, di.imag],
                [M21.real, -M21.imag, M22.real, -M22.imag, dp.real],
                [M21.imag, M21.real, M22.imag, M22.real, dp.imag],
                [0.0, 0.0, 0.0, 0.0, 1.0]]
        assert F.tolist() == want


def _numpy_update(c, p, x, P, y, u, d):
    """Paper eq. 36 in numpy (predict P- = F P F^T + Q, update with y), from ekf_model."""
    xn, (M11, M12, M21, M22), (di, dp) = ekf_model(c, TS, x, u[0], u[1], d[0], d[1])
    F = np.eye(5)
    F[:4] = [[M11.real, -M11.imag, M12.real, -M12.imag, di.real],
             [M11.imag, M11.real, M12.imag, M12.real, di.imag],
             [M21.real, -M21.imag, M22.real, -M22.imag, dp.real],
             [M21.imag, M21.real, M22.imag, M22.real, dp.imag]]
    Pm = F @ P @ F.T + np.diag(p.q)
    PC = Pm[:, :2].copy()
    if p.phi_min > 0 and xn[2] ** 2 + xn[3] ** 2 < p.phi_min ** 2:
        PC[4] = 0.0
        Pm[4, :4] = 0.0
        Pm[:4, 4] = 0.0
    S = PC[:2].copy() + np.diag(p.r)
    S[0, 1] = S[1, 0] = 0.5 * (S[0, 1] + S[1, 0])
    Kg = PC @ np.linalg.inv(S)
    nu = np.asarray(y) - xn[:2]
    Pn = Pm - Kg @ PC.T
    return np.asarray(xn) + Kg @ nu, 0.5 * (Pn + Pn.T), nu, S


@pytest.mark.parametrize('phi_min', [0.0, 0.5])
def test_update_equals_numpy_filter(phi_min):
    rng = np.random.default_rng(5)
    c = MOTOR.coefficients()
    p = EKFParams(phi_min=phi_min)
    kc = _consts(c, p)
    for _ in range(300):
        x, u, d = _random_case(rng)
        A = rng.normal(0, 1, (5, 5))
        P = A @ A.T * np.array(p.p0) ** 0.5 * np.array(p.p0)[:, None] ** 0.5 + np.eye(5)
        y = rng.normal(0, 5, 2)
        x_ref, P_ref, nu_ref, S_ref = _numpy_update(c, p, x, P, y, u, d)
        xk = np.array(x)
        Pk = P.copy()
        out = np.zeros(K.OUT_LEN)
        K.ekf_step(xk, Pk, np.diag(p.q), kc, y[0], y[1], u[0], u[1], d[0], d[1], np.eye(5),
                   np.empty((5, 5)), out)
        scale = np.abs(P_ref).max()
        assert np.abs(Pk - P_ref).max() <= 1e-12 * scale
        assert np.array_equal(Pk, Pk.T)
        np.testing.assert_allclose(xk, x_ref, rtol=1e-11, atol=1e-11)
        assert (out[K.O_NA], out[K.O_NB]) == tuple(nu_ref)    # same subtraction, exact
        np.testing.assert_allclose([out[K.O_S11], out[K.O_S12], out[K.O_S22]],
                                   [S_ref[0, 0], S_ref[0, 1], S_ref[1, 1]], rtol=1e-12)
        nis = nu_ref @ np.linalg.solve(S_ref, nu_ref)
        assert out[K.O_NIS] == pytest.approx(nis, rel=1e-9)


def test_filter_class_runs_the_kernel():
    """ExtendedKalmanFilter.step publishes exactly what the kernel computed (no copy drift),
    and integer arguments are accepted (the signature converts them to float64)."""
    ekf = ExtendedKalmanFilter(MOTOR, TS)
    ekf.reset([1.0, -0.5, 0.3, 0.6, 40.0])
    x = np.array([1.0, -0.5, 0.3, 0.6, 40.0])
    P = ekf.P.copy()
    out = np.zeros(K.OUT_LEN)
    K.ekf_step(x, P, np.diag(ekf.params.q), _consts(MOTOR.coefficients()), 1.1, -0.4, 200.0,
               -30.0, 0.0, 0.0, np.eye(5), np.empty((5, 5)), out)
    P_before = ekf.P
    ekf.step(1.1, -0.4, 200, -30)
    assert ekf.x_hat == x.tolist()
    assert np.array_equal(ekf.P, P)
    assert ekf.P is not P_before                    # replaced, not mutated (Observer contract)
    assert ekf.i_pred == (out[K.O_I1R], out[K.O_I1I])
    assert ekf.innovation == (out[K.O_NA], out[K.O_NB])
    assert ekf.nis == out[K.O_NIS]


# --------------------------------------------------------------------------------------------
# joint resistance factor: kappa = x[5] (EKFParams.q_r, issue 8)
# --------------------------------------------------------------------------------------------
def _step6(kc, x6, P6, Q6, y, u, d):
    x = np.array(x6, dtype=float)
    P = np.array(P6, dtype=float)
    F = np.eye(6)
    out = np.zeros(K.OUT_LEN)
    K.ekf_step(x, P, Q6, kc, y[0], y[1], u[0], u[1], d[0], d[1], F, np.empty((6, 6)), out)
    return x, P, F, out


@pytest.mark.parametrize('kappa', [0.7, 1.0, 1.9])
def test_kappa_column_matches_finite_differences(kappa):
    """The kappa column of F is d(i, phi)_next / d kappa of the discrete map (ekf_model with
    Rs, Rr = kappa x nominal), central differences; the prediction itself equals ekf_model's
    with the scaled coefficients to rounding (a1 n kappa vs a1 of kappa Rs)."""
    rng = np.random.default_rng(3)
    kc = _consts(MOTOR.coefficients())
    eps = 1e-6
    for _ in range(50):
        x, u, d = _random_case(rng)
        _, _, F, out = _step6(kc, x + [kappa], np.eye(6), np.zeros((6, 6)), (0.0, 0.0), u, d)
        xn = ekf_model(MOTOR.coefficients(kappa, kappa), TS, x, u[0], u[1], d[0], d[1],
                       jacobian=False)[0]
        np.testing.assert_allclose([out[K.O_I1R], out[K.O_I1I], out[K.O_P1R], out[K.O_P1I]],
                                   xn[:4], rtol=1e-12, atol=1e-12)
        hi = ekf_model(MOTOR.coefficients(kappa + eps, kappa + eps), TS, x, u[0], u[1],
                       d[0], d[1], jacobian=False)[0]
        lo = ekf_model(MOTOR.coefficients(kappa - eps, kappa - eps), TS, x, u[0], u[1],
                       d[0], d[1], jacobian=False)[0]
        fd = (np.array(hi[:4]) - np.array(lo[:4])) / (2 * eps)
        np.testing.assert_allclose(F[:4, 5], fd, rtol=1e-6, atol=1e-7 * np.abs(fd).max())
        assert F[4:].tolist() == np.eye(6)[4:].tolist()


def test_six_state_with_known_kappa_is_the_five_state_filter():
    """kappa with zero variance and zero process noise: the 6-state step gives the 5-state
    filter's estimate and covariance bit for bit (its terms add exact zeros) and kappa stays."""
    rng = np.random.default_rng(8)
    c = MOTOR.coefficients()
    p = EKFParams(phi_min=0.5)
    kc = _consts(c, p)
    for _ in range(100):
        x, u, d = _random_case(rng)
        A = rng.normal(0, 1, (5, 5))
        P = A @ A.T + np.eye(5)
        y = rng.normal(0, 5, 2)
        x5, P5 = np.array(x), P.copy()
        out5 = np.zeros(K.OUT_LEN)
        K.ekf_step(x5, P5, np.diag(p.q), kc, y[0], y[1], u[0], u[1], d[0], d[1], np.eye(5),
                   np.empty((5, 5)), out5)
        P6 = np.zeros((6, 6))
        P6[:5, :5] = P
        Q6 = np.zeros((6, 6))
        Q6[:5, :5] = np.diag(p.q)
        x6, P6n, _, out6 = _step6(kc, x + [1.0], P6, Q6, y, u, d)
        assert x6[:5].tolist() == x5.tolist() and x6[5] == 1.0
        assert np.array_equal(P6n[:5, :5], P5)
        assert np.array_equal(out6, out5)


def _joint_numpy(kc, x6, P6, Q6, y, u, d, hold):
    """Reference update from the kernel's F: optimal gain, or (hold) the Schmidt consider
    update, Joseph form with kappa's gain row zeroed: P+ = (I - K'C) P- (I - K'C)^T + K'RK'^T."""
    _, _, F, _ = _step6(kc, x6, np.eye(6), np.zeros((6, 6)), y, u, d)
    xn = ekf_model(MOTOR.coefficients(x6[5], x6[5]), TS, x6[:5], u[0], u[1], d[0], d[1],
                   jacobian=False)[0] + [x6[5]]
    Pm = F @ P6 @ F.T + Q6
    C = np.zeros((2, 6))
    C[0, 0] = C[1, 1] = 1.0
    R = np.diag([kc[K.C_R1], kc[K.C_R2]])
    S = C @ Pm @ C.T + R
    Kg = Pm @ C.T @ np.linalg.inv(S)
    if hold:
        Kg[5] = 0.0
    IKC = np.eye(6) - Kg @ C
    Pn = IKC @ Pm @ IKC.T + Kg @ R @ Kg.T
    return np.asarray(xn) + Kg @ (np.asarray(y) - np.asarray(xn[:2])), Pn


@pytest.mark.parametrize('hold', [False, True])
def test_joint_update_equals_numpy_filter(hold):
    """6-state update (kappa estimated, or held as a consider parameter when hold_resistance
    is set) against the textbook filter in numpy (Joseph form)."""
    rng = np.random.default_rng(21)
    p = EKFParams(r_hold_regen=False)     # random states regenerate half the time
    kc = _consts(MOTOR.coefficients(), p, hold=hold)
    q6 = np.diag(list(p.q) + [1e-9])
    for _ in range(200):
        x, u, d = _random_case(rng)
        x6 = x + [float(rng.uniform(0.6, 1.8))]
        A = rng.normal(0, 1, (6, 6))
        P = A @ A.T + np.eye(6)
        P[5] *= 0.1
        P[:, 5] *= 0.1
        y = rng.normal(0, 5, 2)
        x_ref, P_ref = _joint_numpy(kc, x6, P, q6, y, u, d, hold)
        xk, Pk, _, _ = _step6(kc, x6, P, q6, y, u, d)
        assert np.abs(Pk - P_ref).max() <= 1e-9 * np.abs(P_ref).max()
        np.testing.assert_allclose(xk[:5], x_ref[:5], rtol=1e-9, atol=1e-9)
        want_r = min(max(x_ref[5], p.r_factor_min), p.r_factor_max)
        assert xk[5] == pytest.approx(want_r, rel=1e-9, abs=1e-12)
        if hold:
            assert xk[5] == x6[5]
            assert Pk[5, 5] == pytest.approx(P[5, 5] + 1e-9, rel=1e-12)


def test_kappa_held_while_regenerating():
    """r_hold_regen: with the a-priori omega T_e < -1 W kappa is not corrected; motoring it is
    (the same state with the speed's sign flipped gives negative power)."""
    p = EKFParams()
    kc = _consts(MOTOR.coefficients(), p)
    x = [2.0, 3.0, 0.8, 0.0, 50.0, 1.0]        # T_e = k_T phi_a i_b > 0, omega > 0: motoring
    P = np.eye(6) * 0.01
    Q6 = np.diag(list(p.q) + [1e-9])
    y = (2.3, 2.6)
    xm = _step6(kc, x, P, Q6, y, (200.0, 100.0), (0.0, 0.0))[0]
    x_reg = list(x)
    x_reg[4] = -50.0
    xr = _step6(kc, x_reg, P, Q6, y, (200.0, 100.0), (0.0, 0.0))[0]
    assert xm[5] != 1.0
    assert xr[5] == 1.0
