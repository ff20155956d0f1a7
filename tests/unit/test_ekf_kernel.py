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


def _consts(c, p=EKFParams(), Ts=TS):
    kc = np.zeros(K.CONST_LEN)
    kc[K.C_H] = Ts
    kc[K.C_HH6] = Ts * Ts / 6.0
    kc[K.C_HHH24] = Ts * Ts * Ts / 24.0
    kc[K.C_A1], kc[K.C_A3], kc[K.C_A4], kc[K.C_A5] = c.a1, c.a3, c.a4, c.a5
    kc[K.C_G], kc[K.C_P] = c.g, float(c.p)
    kc[K.C_R1], kc[K.C_R2] = p.r
    kc[K.C_PHIMIN2] = p.phi_min ** 2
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
