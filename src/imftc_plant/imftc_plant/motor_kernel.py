"""Compiled RK4 integration of the induction motor (paper eq. 1-5 + mechanics).

Not in the paper (implementation). ``InductionMotor.step`` calls :func:`rk4_steps`, so the plant
node and the monolithic simulator run this one code path. The expressions and their order are
those of :func:`imftc_plant.motor.derivatives` and :func:`imftc_plant.motor.rk4_step` (the
readable reference; tests/unit/test_motor_kernel.py holds the two bitwise equal). numba runs
without fastmath: no reassociation, no fused multiply-add.

The signature is given, so the kernel is compiled (or loaded from numba's on-disk cache,
NUMBA_CACHE_DIR) when this module is imported, before a node announces itself ready.
"""
from __future__ import annotations

import math

import numpy as np
from imftc_common.jit import njit

# c[] indices: the MotorCoeffs fields the derivatives use (p as float: p * omega is the same
# product in Python, where the int is converted exactly)
C_A1, C_A2, C_A3, C_A4, C_A5, C_G, C_P, C_KT, C_FV, C_J = range(10)
CONST_LEN = 10
TWO_PI = 2.0 * math.pi


def coeff_vector(c) -> np.ndarray:
    """float64[CONST_LEN] of a MotorCoeffs for :func:`rk4_steps`."""
    v = np.empty(CONST_LEN)
    v[C_A1], v[C_A2], v[C_A3], v[C_A4], v[C_A5] = c.a1, c.a2, c.a3, c.a4, c.a5
    v[C_G], v[C_P], v[C_KT], v[C_FV], v[C_J] = c.g, float(c.p), c.k_T, c.f_v, c.J
    return v


@njit(cache=True, inline='always')
def _derivatives(c, i_sa, i_sb, phi_ra, phi_rb, omega, u_a, u_b, T_L, f_s1, f_s2, k):
    """motor.derivatives into k[0:5] (paper eq. 1-2 and J omega' = T_e - T_L - f_v omega)."""
    w_e = c[C_P] * omega
    k[0] = c[C_A1] * i_sa + c[C_A2] * phi_ra + c[C_A3] * w_e * phi_rb + c[C_G] * u_a + f_s1
    k[1] = c[C_A1] * i_sb - c[C_A3] * w_e * phi_ra + c[C_A2] * phi_rb + c[C_G] * u_b + f_s2
    k[2] = c[C_A4] * i_sa + c[C_A5] * phi_ra - w_e * phi_rb
    k[3] = c[C_A4] * i_sb + w_e * phi_ra + c[C_A5] * phi_rb
    T_e = c[C_KT] * (phi_ra * i_sb - phi_rb * i_sa)
    k[4] = (T_e - T_L - c[C_FV] * omega) / c[C_J]


@njit('void(f8[::1], f8[::1], f8, f8, f8, f8, i8, f8, f8)', cache=True)
def rk4_steps(x, c, u_a, u_b, T_L, h, n_sub, f_s1, f_s2):
    """n_sub classical RK4 steps of length h in place on x (6 states, theta wrapped to
    [0, 2 pi)), inputs held (motor.rk4_step, repeated as InductionMotor.step does)."""
    k1 = np.empty(5)
    k2 = np.empty(5)
    k3 = np.empty(5)
    k4 = np.empty(5)
    hh = 0.5 * h
    s = h / 6.0
    for _ in range(n_sub):
        i1 = x[0]
        i2 = x[1]
        p1 = x[2]
        p2 = x[3]
        w = x[4]
        th = x[5]
        _derivatives(c, i1, i2, p1, p2, w, u_a, u_b, T_L, f_s1, f_s2, k1)
        _derivatives(c, i1 + hh * k1[0], i2 + hh * k1[1], p1 + hh * k1[2], p2 + hh * k1[3],
                     w + hh * k1[4], u_a, u_b, T_L, f_s1, f_s2, k2)
        _derivatives(c, i1 + hh * k2[0], i2 + hh * k2[1], p1 + hh * k2[2], p2 + hh * k2[3],
                     w + hh * k2[4], u_a, u_b, T_L, f_s1, f_s2, k3)
        _derivatives(c, i1 + h * k3[0], i2 + h * k3[1], p1 + h * k3[2], p2 + h * k3[3],
                     w + h * k3[4], u_a, u_b, T_L, f_s1, f_s2, k4)
        for j in range(5):
            x[j] = x[j] + s * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        w2 = w + hh * k1[4]
        w3 = w + hh * k2[4]
        w4 = w + h * k3[4]
        x[5] = (th + s * (w + 2.0 * w2 + 2.0 * w3 + w4)) % TWO_PI
