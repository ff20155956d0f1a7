"""Compiled EV stage: driver reference (paper eq. 29-30 inputs) and vehicle load (eq. 12-18).

Not in the paper (implementation, issue 9 item 5). ``Driver.speed/flux/reference``,
``Vehicle.step`` and ``EVStage.step`` call these kernels, so the EV node, the monolithic
simulator and the fused loop run one code path (kernels.md). The expressions and their order
are those of the Python code they replace (driver.py, vehicle.py: the derivations are in their
docstrings); numba without fastmath and the same libm (sin, cos, atan, tanh, expm1) give the
same bits, so the bags are unchanged.

Arrays (float64, built once by Driver / Vehicle / EVStage):

* driver ``dc``: the D_* constants, then the n corners' arrays at their offsets (driver_offsets):
  ``tc`` (corner times), ``tc_end`` (tc + T_b), ``ds`` (slope changes), ``P_ds``, ``P_c``
  (prefix sums, n + 1 elements);
* vehicle ``vh``: the V_* constants, then the S_* state (V_v, then the outputs at t_k).

One array each, not one per quantity: every array argument costs ~0.15 us of unboxing when
the kernel is called from Python (the node's step), nothing inside the fused loop.
* EV stage ``ix`` (int64, X_* order): the field positions of MOTOR_STATE.omega,
  LOAD_TORQUE.T_L, EV_STATE (11) and REFERENCE (6) in the contract as it is when the stage is
  built (never numba globals: tests/unit/test_named_fields.py reorders the contract).
"""
from __future__ import annotations

import math

from imftc_common.jit import njit

# driver dc[] indices: constants (D_N: number of corners, D_TS: the sample period, set by
# the EV stage)
D_W0, D_TB, D_INV_TB, D_PHI, D_TF, D_INV_TF, D_N, D_TS = range(8)
D_LEN = 8
# vehicle vh[] indices: constants (V_N_SUB as float; V_VEHICLE 0: the EV stage's
# constant-torque load V_T_CONST, no vehicle)
(V_INV_G, V_R_W, V_R, V_N, V_NN, V_INV_M, V_C_AD, V_F_RO0, V_K_SF, V_V_EPS, V_V_ROLL, V_B,
 V_C, V_D, V_E, V_N_SUB, V_VEHICLE, V_T_CONST) = range(18)
V_LEN = 18
# vehicle vh[] indices after the constants: V_v (the state, at t_k+1 after a step), then the
# outputs of t_k
(S_V_V, S_V_V_K, S_V_W, S_OMEGA_W, S_SLIP, S_MU, S_F_L, S_F_R, S_F_AD, S_F_RO, S_F_PR,
 S_F_SF, S_P_V, S_T_L, S_DTL) = range(V_LEN, V_LEN + 15)
VH_LEN = V_LEN + 15
# EV stage ix[] indices: MOTOR_STATE.omega, LOAD_TORQUE.T_L, EV_STATE in the order below,
# REFERENCE in the order below
X_OMEGA, X_T_L = 0, 1
EV_FIELDS = ('V_v', 'V_w', 'omega_w', 'slip', 'F_L', 'F_r', 'F_ad', 'F_ro', 'F_pr', 'F_sf',
             'P_v')
REF_FIELDS = ('omega_ref', 'd_omega_ref', 'dd_omega_ref', 'phi_ref', 'd_phi_ref', 'dd_phi_ref')
X_EV = 2
X_REF = X_EV + len(EV_FIELDS)
IX_LEN = X_REF + len(REF_FIELDS)
# the vehicle state feeding each EV_STATE field (V_v is the speed AT t_k: V_v_k)
_EV_OF_STATE = (S_V_V_K, S_V_W, S_OMEGA_W, S_SLIP, S_F_L, S_F_R, S_F_AD, S_F_RO, S_F_PR,
                S_F_SF, S_P_V)


def driver_offsets(n: int):
    """Offsets in dc of tc, tc_end, ds, P_ds, P_c for n corners (length D_LEN + 5 n + 2)."""
    return D_LEN, D_LEN + n, D_LEN + 2 * n, D_LEN + 3 * n, D_LEN + 4 * n + 1


@njit(cache=True, inline='always')
def _bisect_right(a, lo, hi, t):
    """bisect.bisect_right(a[lo:hi], t) + lo on a sorted float64 slice."""
    while lo < hi:
        mid = (lo + hi) // 2
        if t < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit('UniTuple(f8, 3)(f8, f8[::1])', cache=True)
def speed(t, dc):
    """Driver.speed: (omega_ref, d omega_ref/dt, d2 omega_ref/dt2) at t (eq. 30 inputs)."""
    n = int(dc[D_N])
    o_tc = D_LEN                    # driver_offsets
    o_te = o_tc + n
    o_ds = o_te + n
    o_pd = o_ds + n
    o_pc = o_pd + n + 1
    nd = _bisect_right(dc, o_te, o_te + n, t) - o_te   # corners whose blend is complete
    ns = _bisect_right(dc, o_tc, o_tc + n, t) - o_tc   # corners that have started
    w = dc[D_W0] + dc[o_pd + nd] * t - dc[o_pc + nd]
    dw = dc[o_pd + nd]
    ddw = 0.0
    if ns > nd:
        Tb = dc[D_TB]
        inv = dc[D_INV_TB]
        for j in range(nd, ns):
            x = (t - dc[o_tc + j]) * inv
            x2 = x * x
            d = dc[o_ds + j]
            w += d * Tb * (x2 * x - 0.5 * x2 * x2)
            dw += d * (3.0 * x2 - 2.0 * x2 * x)
            ddw += d * 6.0 * x * (1.0 - x) * inv
    return w, dw, ddw


@njit('UniTuple(f8, 3)(f8, f8[::1])', cache=True)
def flux(t, dc):
    """Driver.flux: (phi_ref, d phi_ref/dt, d2 phi_ref/dt2) at t (eq. 29 inputs)."""
    if dc[D_TF] <= 0.0:
        return dc[D_PHI], 0.0, 0.0
    x = t * dc[D_INV_TF]
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return dc[D_PHI], 0.0, 0.0
    x2 = x * x
    y = 1.0 - x
    p = dc[D_PHI]
    inv = dc[D_INV_TF]
    return (p * x2 * x * (10.0 - 15.0 * x + 6.0 * x2),
            p * 30.0 * x2 * y * y * inv,
            p * 60.0 * x * y * (1.0 - 2.0 * x) * inv * inv)


@njit('f8(f8[::1], f8, f8)', cache=True)
def vehicle_step(vh, omega, Ts):
    """Vehicle.step: T_L for [t_k, t_k+Ts] from the state at t_k, outputs of t_k into vh,
    V_v advanced by Ts with n_sub exponential-Euler sub-steps (eq. 13-17)."""
    B = vh[V_B]
    C = vh[V_C]
    D = vh[V_D]
    E = vh[V_E]
    v_eps = vh[V_V_EPS]
    inv_vr = 1.0 / vh[V_V_ROLL]
    BCD = B * C * D
    N = vh[V_N]
    c_ad = vh[V_C_AD]
    F_ro0 = vh[V_F_RO0]
    k_sf = vh[V_K_SF]
    F_pr = vh[S_F_PR]
    omega_w = omega * vh[V_INV_G]
    V_w = vh[V_R_W] * omega_w
    aW = V_w if V_w >= 0.0 else -V_w
    V = vh[S_V_V]
    n_sub = int(vh[V_N_SUB])
    h = Ts / n_sub
    nN_M = vh[V_NN] * vh[V_INV_M]
    inv_M = vh[V_INV_M]
    T_L = 0.0
    for k in range(n_sub):
        aV = V if V >= 0.0 else -V
        # guarded slip (eq. 16)
        den = aW if aW >= aV else aV
        if den < v_eps:
            den = v_eps
        lam = (V_w - V) / den
        # Magic Formula (eq. 15)
        x = B * lam
        phi = x - E * (x - math.atan(x))
        ang = C * math.atan(phi)
        mu = D * math.sin(ang)
        # road load (eq. 17)
        th = math.tanh(V * inv_vr)
        F_ad = c_ad * V * aV
        F_ro = F_ro0 * th
        F_sf = k_sf * V
        F_r = F_ad + F_ro + F_pr + F_sf
        if k == 0:
            vh[S_V_V_K] = V
            vh[S_OMEGA_W] = omega_w
            vh[S_V_W] = V_w
            vh[S_SLIP] = lam
            vh[S_MU] = mu
            F_L = mu * N
            vh[S_F_L] = F_L
            vh[S_F_AD] = F_ad
            vh[S_F_RO] = F_ro
            vh[S_F_SF] = F_sf
            vh[S_F_R] = F_r
            vh[S_P_V] = V * F_r
            T_L = F_L * vh[V_R]
            vh[S_T_L] = T_L
            # dT_L/domega = r^2 N mu'(lambda) d lambda/d V_w (optional semi-implicit coupling)
            dmu = (D * math.cos(ang) * C / (1.0 + phi * phi)
                   * (B * (1.0 - E) + E * B / (1.0 + x * x)))
            if aW > aV and aW > v_eps:
                dlw = (1.0 - lam) / den if V_w > 0.0 else (1.0 + lam) / den
            else:
                dlw = 1.0 / den
            r = vh[V_R]
            vh[S_DTL] = r * r * N * dmu * dlw
        # eq. 13: M dV/dt = n F_L - F_r, exponential Euler with the stiffness c >= 0: tyre
        # chord mu/lambda (it always pulls V_v towards V_w), road load tangent
        f = nN_M * mu - F_r * inv_M
        q = mu / lam if (x > 1e-6 or x < -1e-6) else BCD
        c = nN_M * q / den + (2.0 * c_ad * aV + F_ro0 * (1.0 - th * th) * inv_vr
                              + k_sf) * inv_M
        hc = h * c
        if hc > 1e-12:
            V -= f * math.expm1(-hc) / c     # exponential Euler: V + f (1 - e^{-hc}) / c
        else:
            V += h * f
    vh[S_V_V] = V
    return T_L


@njit('void(i8, f8[::1], f8[::1], f8[::1], f8[::1], i8[::1], f8[::1], f8[::1])', cache=True)
def ev_step(k, motor_state, load_out, ev_out, ref_out, ix, dc, vh):
    """EVStage.jit_step: from /motor/state(k) the load torque for [t_k, t_k+1], the EV state
    at t_k and the driver reference at t_k (Driver.reference at t = k Ts)."""
    Ts = dc[D_TS]
    t = k * Ts
    w, dw, ddw = speed(t, dc)
    p, dp, ddp = flux(t, dc)
    ref_out[ix[X_REF]] = w
    ref_out[ix[X_REF + 1]] = dw
    ref_out[ix[X_REF + 2]] = ddw
    ref_out[ix[X_REF + 3]] = p
    ref_out[ix[X_REF + 4]] = dp
    ref_out[ix[X_REF + 5]] = ddp
    if vh[V_VEHICLE] == 0.0:               # constant-torque load: no vehicle, EV state zero
        load_out[ix[X_T_L]] = vh[V_T_CONST]
        for j in range(len(_EV_OF_STATE)):
            ev_out[ix[X_EV + j]] = 0.0
        return
    load_out[ix[X_T_L]] = vehicle_step(vh, motor_state[ix[X_OMEGA]], Ts)
    for j in range(len(_EV_OF_STATE)):
        ev_out[ix[X_EV + j]] = vh[_EV_OF_STATE[j]]
