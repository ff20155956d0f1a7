"""Compiled RK4 integration of the induction motor (paper eq. 1-5 + mechanics).

Not in the paper (implementation). ``InductionMotor.step`` calls :func:`rk4_steps`, so the plant
node and the monolithic simulator run this one code path. The expressions and their order are
those of :func:`imftc_plant.motor.derivatives` and :func:`imftc_plant.motor.rk4_step` (the
readable reference; tests/unit/test_motor_kernel.py holds the two bitwise equal). numba runs
without fastmath: no reassociation, no fused multiply-add.

The signature is given, so the kernel is compiled (or loaded from numba's on-disk cache,
NUMBA_CACHE_DIR) when this module is imported, before a node announces itself ready.

The plant stage's kernels (:func:`plant_state`, :func:`plant_advance`, ``PlantStage.jit_*``)
add the Rs/Rr change (scenario ``parameter_change``) and the eq. 1 dynamics fault f_s
(:func:`.faults_kernel.dynamics_value`, compiled into this module's cache entries: after an
edit of faults_kernel.py clear NUMBA_CACHE_DIR, numba does not track the callee's file).
Their arrays: ``x`` the state (6), ``pc`` constants (``PC_*``), ``pix`` the selected Rs/Rr row
(state) and contract positions (``PI_*``, built from ``contract.<TOPIC>.idx`` at
construction), ``cv`` the coefficient rows (nominal, changed), ``kb`` RK4 scratch, and the
dynamics fault source's ``df``, ``di``.
"""
from __future__ import annotations

import math

import numpy as np
from imftc_common.jit import njit

from .faults_kernel import dynamics_value

# c[] indices: the MotorCoeffs fields the derivatives use (p as float: p * omega is the same
# product in Python, where the int is converted exactly)
C_A1, C_A2, C_A3, C_A4, C_A5, C_G, C_P, C_KT, C_FV, C_J = range(10)
CONST_LEN = 10
TWO_PI = 2.0 * math.pi
SCRATCH_LEN = 20                 # the four RK4 stages k1..k4 (5 each)

PC_TS, PC_H, PC_START, PC_END = 0, 1, 2, 3       # Ts, Ts / n_sub, parameter_change window
PC_RS, PC_RR = 4, 6                              # Rs, Rr of the rows (nominal, changed)
PC_LEN = 8
PI_SEL, PI_NSUB = 0, 1                           # state: the cv row in force; n_sub
PI_U_A, PI_U_B, PI_T_L = 2, 3, 4                 # VOLTAGE u_alpha, u_beta; LOAD_TORQUE T_L
PI_STATE = 5                                     # MOTOR_STATE i_s_alpha .. theta, torque_e,
PI_LEN = 14                                      # Rs, Rr (9)


def coeff_vector(c) -> np.ndarray:
    """float64[CONST_LEN] of a MotorCoeffs for :func:`rk4_steps`."""
    v = np.empty(CONST_LEN)
    v[C_A1], v[C_A2], v[C_A3], v[C_A4], v[C_A5] = c.a1, c.a2, c.a3, c.a4, c.a5
    v[C_G], v[C_P], v[C_KT], v[C_FV], v[C_J] = c.g, float(c.p), c.k_T, c.f_v, c.J
    return v


@njit(cache=True, inline='always')
def _derivatives(c, i_sa, i_sb, phi_ra, phi_rb, omega, u_a, u_b, T_L, f_s1, f_s2, k, o):
    """motor.derivatives into k[o:o+5] (paper eq. 1-2 and J omega' = T_e - T_L - f_v omega)."""
    w_e = c[C_P] * omega
    k[o] = c[C_A1] * i_sa + c[C_A2] * phi_ra + c[C_A3] * w_e * phi_rb + c[C_G] * u_a + f_s1
    k[o + 1] = c[C_A1] * i_sb - c[C_A3] * w_e * phi_ra + c[C_A2] * phi_rb + c[C_G] * u_b + f_s2
    k[o + 2] = c[C_A4] * i_sa + c[C_A5] * phi_ra - w_e * phi_rb
    k[o + 3] = c[C_A4] * i_sb + w_e * phi_ra + c[C_A5] * phi_rb
    T_e = c[C_KT] * (phi_ra * i_sb - phi_rb * i_sa)
    k[o + 4] = (T_e - T_L - c[C_FV] * omega) / c[C_J]


@njit('void(f8[::1], f8[::1], f8, f8, f8, f8, i8, f8, f8, f8[::1])', cache=True)
def rk4_steps(x, c, u_a, u_b, T_L, h, n_sub, f_s1, f_s2, kb):
    """n_sub classical RK4 steps of length h in place on x (6 states, theta wrapped to
    [0, 2 pi)), inputs held (motor.rk4_step, repeated as InductionMotor.step does); kb is
    scratch (SCRATCH_LEN) for the stages k1..k4 = kb[0:5], kb[5:10], kb[10:15], kb[15:20]."""
    hh = 0.5 * h
    s = h / 6.0
    for _ in range(n_sub):
        i1 = x[0]
        i2 = x[1]
        p1 = x[2]
        p2 = x[3]
        w = x[4]
        th = x[5]
        _derivatives(c, i1, i2, p1, p2, w, u_a, u_b, T_L, f_s1, f_s2, kb, 0)
        _derivatives(c, i1 + hh * kb[0], i2 + hh * kb[1], p1 + hh * kb[2], p2 + hh * kb[3],
                     w + hh * kb[4], u_a, u_b, T_L, f_s1, f_s2, kb, 5)
        _derivatives(c, i1 + hh * kb[5], i2 + hh * kb[6], p1 + hh * kb[7], p2 + hh * kb[8],
                     w + hh * kb[9], u_a, u_b, T_L, f_s1, f_s2, kb, 10)
        _derivatives(c, i1 + h * kb[10], i2 + h * kb[11], p1 + h * kb[12], p2 + h * kb[13],
                     w + h * kb[14], u_a, u_b, T_L, f_s1, f_s2, kb, 15)
        for j in range(5):
            x[j] = x[j] + s * (kb[j] + 2.0 * kb[5 + j] + 2.0 * kb[10 + j] + kb[15 + j])
        w2 = w + hh * kb[4]
        w3 = w + hh * kb[9]
        w4 = w + h * kb[14]
        x[5] = (th + s * (w + 2.0 * w2 + 2.0 * w3 + w4)) % TWO_PI


# --------------------------------------------------------------------------------------------
# The plant stage (PlantStage.jit_state / jit_advance)
# --------------------------------------------------------------------------------------------
def plant_positions(C) -> np.ndarray:
    """The contract positions of ``pix`` (PI_U_A ..) from the contract module C."""
    s = C.MOTOR_STATE.idx
    return np.array([C.VOLTAGE.idx.u_alpha, C.VOLTAGE.idx.u_beta, C.LOAD_TORQUE.idx.T_L,
                     s.i_s_alpha, s.i_s_beta, s.phi_r_alpha, s.phi_r_beta, s.omega, s.theta,
                     s.torque_e, s.Rs, s.Rr], dtype=np.int64)


@njit('void(f8, f8[::1], i8[::1])', cache=True)
def select_resistances(t, pc, pix):
    """The coefficient row in force at t: changed Rs, Rr for start <= t < end (scenario
    parameter_change, ParameterChange.factors), else nominal."""
    pix[PI_SEL] = 1 if pc[PC_START] <= t < pc[PC_END] else 0


@njit('void(f8[::1], f8[::1], f8[::1], i8[::1], f8[:, ::1])', cache=True)
def motor_state(state_out, x, pc, pix, cv):
    """/motor/state values at t_k: the state, the torque k_T (phi_ra i_sb - phi_rb i_sa) of
    motor.torque_e, Rs and Rr over [t_k, t_k+1) (PlantStage.state_values calls it with the
    arrays it reads: numba's dispatch costs ~50 ns per array argument)."""
    sel = pix[PI_SEL]
    for j in range(6):
        state_out[pix[PI_STATE + j]] = x[j]
    state_out[pix[PI_STATE + 6]] = cv[sel, C_KT] * (x[2] * x[1] - x[3] * x[0])
    state_out[pix[PI_STATE + 7]] = pc[PC_RS + sel]
    state_out[pix[PI_STATE + 8]] = pc[PC_RR + sel]


@njit('void(f8[::1], f8[::1], f8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], i8[::1])',
      cache=True)
def plant_state(state_out, x, pc, pix, cv, kb, df, di):
    """``PlantStage.jit_state``: :func:`motor_state` with the stage's jit_args."""
    motor_state(state_out, x, pc, pix, cv)


@njit('void(i8, f8, f8, f8, f8[::1], f8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], i8[::1])',
      cache=True)
def plant_step(k, u_a, u_b, T_L, x, pc, pix, cv, kb, df, di):
    """From t_k to t_k+1 with voltage(k), load(k), Rs/Rr(t_k) and f_s(t_k) held (eq. 1-5),
    then the Rs/Rr row of t_k+1."""
    f_s1, f_s2 = dynamics_value(k * pc[PC_TS], df, di)
    rk4_steps(x, cv[pix[PI_SEL]], u_a, u_b, T_L, pc[PC_H], pix[PI_NSUB], f_s1, f_s2, kb)
    select_resistances((k + 1) * pc[PC_TS], pc, pix)


@njit('void(i8, f8[::1], f8[::1], f8[::1], f8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], '
      'i8[::1])', cache=True)
def plant_advance(k, volt, load, x, pc, pix, cv, kb, df, di):
    """``PlantStage.jit_advance``: :func:`plant_step` on the /control/voltage and
    /ev/load_torque values arrays."""
    plant_step(k, volt[pix[PI_U_A]], volt[pix[PI_U_B]], load[pix[PI_T_L]], x, pc, pix, cv, kb,
               df, di)
