"""Compiled step of the IOLC (paper eq. 19-30, corrected) with the flux-build-up law.

Not in the paper (implementation). ``IOLC.step`` and the controller kernel call
:func:`iolc_step` (the flux-build-up law with its hysteresis, then :func:`iolc_law`), so the
controller node, the monolithic simulator and the fused loop run one code path. Expressions
and order are those of the Python step they replace (iolc.py); numba without fastmath,
math.cos/sin/sqrt are the C library's as in CPython: bitwise equal (bags unchanged).

Signature given: compiled (or loaded from numba's on-disk cache) at import.
"""
from __future__ import annotations

import math

from imftc_common.jit import njit

(C_A1, C_A2, C_A3, C_A4, C_A5, C_P, C_KJ, C_FJ, C_PHI_MIN, C_Y1_ON, C_K2P, C_K1P, C_K0P,
 C_K2W, C_K1W, C_K0W, C_INV1, C_INV2, C_HALF_TS, C_VMAX, C_TS, C_INTEGRAL, C_Y1_OFF, C_RS, C_LM,
 C_KB, C_I_FLOOR) = range(27)
CONST_LEN = 27
# st[]: integrator states, then the flags/outputs IOLC exposes (buildup, saturated: 0/1)
S_ZPHI, S_ZW, S_BUILDUP, S_SAT, S_Y1, S_Y2 = range(6)
STATE_LEN = 6
O_UA, O_UB, O_SAT = range(3)     # out[]: voltage, saturated (0/1)


@njit('Tuple((f8, f8, b1))(f8, f8, f8)', cache=True)
def limit_voltage(ua, ub, Vmax):
    """Scale (ua, ub) onto the circle |u| = Vmax, keeping its angle (SVPWM linear range).

    Returns (ua, ub, saturated). One definition for the IOLC law below, IOLC.step's build-up
    and the controller's total (IOLC + eq. 43) voltage (imftc_control.iolc re-exports it).
    """
    mag2 = ua * ua + ub * ub
    if mag2 > Vmax * Vmax:
        s = Vmax / math.sqrt(mag2)
        return ua * s, ub * s, True
    return ua, ub, False


@njit('void(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8[::1], f8[::1], f8[::1])',
      cache=True)
def iolc_law(i_a, i_b, pa, pb, w, w_ref, dw_ref, ddw_ref, phr, dphr, ddphr, y1, c, st, out):
    """Eq. 28 with v from eq. 29-30 + integral action, ZOH rotation, voltage limit and
    conditional integration (IOLC.step after the build-up)."""
    a1 = c[C_A1]
    a2 = c[C_A2]
    a3 = c[C_A3]
    a4 = c[C_A4]
    a5 = c[C_A5]
    kJ = c[C_KJ]
    fJ = c[C_FJ]
    w_e = c[C_P] * w
    f1 = i_a * pa + i_b * pb
    f2 = i_b * pa - i_a * pb
    f3 = i_a * i_a + i_b * i_b
    dy1 = 2.0 * a4 * f1 + 2.0 * a5 * y1
    dy2 = kJ * f2 - fJ * w                   # T_L unknown -> 0
    L1 = (2.0 * a4 * a4 * f3 + (2.0 * a1 * a4 + 6.0 * a4 * a5) * f1 + 2.0 * a4 * w_e * f2
          + (2.0 * a2 * a4 + 4.0 * a5 * a5) * y1)
    L2 = kJ * ((a1 + a5) * f2 - w_e * f1 - a3 * w_e * y1) - fJ * dy2
    if phr >= c[C_PHI_MIN]:
        r1 = phr * phr
        dr1 = 2.0 * phr * dphr
        ddr1 = 2.0 * (dphr * dphr + phr * ddphr)
    else:
        r1 = c[C_Y1_ON]
        dr1 = 0.0
        ddr1 = 0.0
    e1 = r1 - y1
    e2 = w_ref - w
    v1 = ddr1 + c[C_K2P] * (dr1 - dy1) + c[C_K1P] * e1 + c[C_K0P] * st[S_ZPHI]
    v2 = ddw_ref + c[C_K2W] * (dw_ref - dy2) + c[C_K1W] * e2 + c[C_K0W] * st[S_ZW]
    inv_y1 = 1.0 / y1
    q1 = (v1 - L1) * c[C_INV1] * inv_y1
    q2 = (v2 - L2) * c[C_INV2] * inv_y1
    ua = pa * q1 - pb * q2
    ub = pb * q1 + pa * q2
    hT = c[C_HALF_TS]
    if hT != 0.0:
        th = hT * (w_e + a4 * f2 * inv_y1)
        ct = math.cos(th)
        s_t = math.sin(th)
        ua, ub = ct * ua - s_t * ub, s_t * ua + ct * ub
    ua, ub, sat = limit_voltage(ua, ub, c[C_VMAX])
    if c[C_INTEGRAL] != 0.0:
        Ts = c[C_TS]
        if sat:
            z = st[S_ZPHI]
            if e1 * z < 0.0:
                zn = z + Ts * e1
                st[S_ZPHI] = zn if zn * z > 0.0 else 0.0
            z = st[S_ZW]
            if e2 * z < 0.0:
                zn = z + Ts * e2
                st[S_ZW] = zn if zn * z > 0.0 else 0.0
        else:
            st[S_ZPHI] += Ts * e1
            st[S_ZW] += Ts * e2
    out[O_UA] = ua
    out[O_UB] = ub
    out[O_SAT] = 1.0 if sat else 0.0


@njit('void(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8[::1], f8[::1], f8[::1])', cache=True)
def iolc_step(i_a, i_b, pa, pb, w, w_ref, dw_ref, ddw_ref, phr, dphr, ddphr, c, st, out):
    """IOLC.step: the flux-build-up law while |phi_r| < phi_min (hysteresis: back only below
    phi_min/2), else :func:`iolc_law`; out = (u_a, u_b, saturated)."""
    y1 = pa * pa + pb * pb
    st[S_Y1] = y1
    st[S_Y2] = w
    if st[S_BUILDUP] != 0.0:
        if y1 >= c[C_Y1_ON]:
            st[S_BUILDUP] = 0.0
    elif y1 < c[C_Y1_OFF]:
        st[S_BUILDUP] = 1.0
    if st[S_BUILDUP] != 0.0:
        # DC magnetising current along the flux (alpha axis while the flux is ~0)
        if y1 > 1e-12:
            r = 1.0 / math.sqrt(y1)
            ca = pa * r
            sa = pb * r
        else:
            ca = 1.0
            sa = 0.0
        floor = c[C_I_FLOOR]
        i_ref = (floor if floor > phr else phr) / c[C_LM]      # max(phi_ref, floor) / Lm
        i_d = ca * i_a + sa * i_b
        i_q = ca * i_b - sa * i_a
        Kb = c[C_KB]
        u_d = c[C_RS] * i_ref + Kb * (i_ref - i_d)
        u_q = -Kb * i_q
        ua, ub, sat = limit_voltage(ca * u_d - sa * u_q, sa * u_d + ca * u_q, c[C_VMAX])
        out[O_UA] = ua
        out[O_UB] = ub
        out[O_SAT] = 1.0 if sat else 0.0
    else:
        iolc_law(i_a, i_b, pa, pb, w, w_ref, dw_ref, ddw_ref, phr, dphr, ddphr, y1, c, st, out)
    st[S_SAT] = out[O_SAT]
