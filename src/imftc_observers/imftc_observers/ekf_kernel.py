"""Compiled step of the EKF (paper eq. 35-37): model, Jacobian, covariance prediction, update.

Not in the paper (implementation). ``ExtendedKalmanFilter.step`` calls :func:`ekf_step`, so the
observer node and the monolithic simulator run this one code path. The operation order of
every scalar and complex expression is that of :func:`imftc_observers.ekf.ekf_model` (the
readable reference; tests/unit/test_ekf_kernel.py holds the two bitwise equal). numba is used
without fastmath, so no reassociation or fused multiply-add is introduced and Python's complex
arithmetic (a real operand promoted to ``complex(x, 0.0)``, CPython 3.11) is reproduced exactly.

The n x n products (F P F^T, K S K^T; n = 5, or 6 with the joint resistance factor) are
explicit loops summing over the inner index in ascending order. numpy's ``dot`` (the code before) hands them to OpenBLAS, whose Haswell kernel
sums in a blocked order with fused multiply-adds, so the covariance (and through the gain the
estimate) differs from the numpy version in the last bits; the loop order here is fixed and
machine independent.

The signature is given, so numba compiles it (or loads it from its on-disk cache,
NUMBA_CACHE_DIR) when this module is imported: a node has it before it announces itself
ready, and integer arguments are converted to float64 instead of compiling a second version.

Constant vector ``c`` (float64[CONST_LEN]): see the ``C_*`` indices; ``out`` receives the
a-priori current, the innovation, S and the NIS (``O_*`` indices).
"""
from __future__ import annotations

import numpy as np
from imftc_common.jit import njit

# c[] indices. C_KT: torque constant k_T (regeneration test of the joint kappa state);
# C_PREGEN: kappa is held (Schmidt update) while omega T_e < -C_PREGEN; C_HOLD > 0: held always;
# C_RMIN, C_RMAX: clamp of kappa.
(C_H, C_HH6, C_HHH24, C_A1, C_A3, C_A4, C_A5, C_G, C_P, C_R1, C_R2, C_PHIMIN2, C_KT, C_PREGEN,
 C_HOLD, C_RMIN, C_RMAX) = range(17)
CONST_LEN = 17
# out[] indices: a-priori i (2), innovation (2), S11, S12, S22, nis, a-priori phi (2)
O_I1R, O_I1I, O_NA, O_NB, O_S11, O_S12, O_S22, O_NIS, O_P1R, O_P1I = range(10)
OUT_LEN = 10


@njit(inline='always')
def _step(x, P, Q, c, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, F, T, out, n):
    """The body of :func:`ekf_step` for a state of n (a literal 5 or 6 at each call, so the
    compiler sees fixed loop bounds and unrolls the small products: measured, the 6-state
    step took 0.47 us with fixed bounds against 0.86 us with n = x.shape[0])."""
    joint = n == 6
    r = x[5] if joint else 1.0
    h = c[C_H]
    hh6 = c[C_HH6]
    hhh24 = c[C_HHH24]
    A1 = c[C_A1]
    a3 = c[C_A3]
    A4 = c[C_A4]
    A5 = c[C_A5]
    a1 = A1 * r
    a4 = A4 * r
    kap = a1 + a3 * a4
    jp = complex(0.0, c[C_P])
    ddel = jp * kap
    i0 = complex(x[0], x[1])
    p0 = complex(x[2], x[3])
    w = x[4]
    g = c[C_G]
    bi = complex(g * u_alpha + d_alpha, g * u_beta + d_beta)
    beta = complex(A5 * r, c[C_P] * w)
    tau = a1 + beta
    delta = beta * kap
    s0 = 1.0 - hh6 * delta - hhh24 * tau * delta
    s1 = 0.5 * h + hh6 * tau + hhh24 * (tau * tau - delta)
    m0 = 1.0 - h * s1 * delta
    m1 = h * (s0 + s1 * tau)
    M11 = m0 + m1 * a1
    m1b = m1 * beta
    M12 = -a3 * m1b
    M21 = a4 * m1
    M22 = m0 + m1b
    hs1a4 = h * s1 * a4
    i1 = M11 * i0 + M12 * p0 + h * (s0 + s1 * a1) * bi
    p1 = M21 * i0 + M22 * p0 + hs1a4 * bi
    ds0 = -hh6 * ddel - hhh24 * (jp * delta + tau * ddel)
    ds1 = hh6 * jp + hhh24 * (2.0 * tau * jp - ddel)
    dm0 = -h * (ds1 * delta + s1 * ddel)
    dm1 = h * (ds0 + ds1 * tau + s1 * jp)
    m1jp = m1 * jp
    dm1b = dm1 * beta
    di = ((dm0 + dm1 * a1) * i0 - a3 * (dm1b + m1jp) * p0
          + h * (ds0 + ds1 * a1) * bi)
    dp = a4 * dm1 * i0 + (dm0 + dm1b + m1jp) * p0 + h * ds1 * a4 * bi
    # Jacobian rows 0-3: real form of M and the omega column (row 4 stays [0 0 0 0 1])
    F[0, 0] = M11.real
    F[0, 1] = -M11.imag
    F[0, 2] = M12.real
    F[0, 3] = -M12.imag
    F[0, 4] = di.real
    F[1, 0] = M11.imag
    F[1, 1] = M11.real
    F[1, 2] = M12.imag
    F[1, 3] = M12.real
    F[1, 4] = di.imag
    F[2, 0] = M21.real
    F[2, 1] = -M21.imag
    F[2, 2] = M22.real
    F[2, 3] = -M22.imag
    F[2, 4] = dp.real
    F[3, 0] = M21.imag
    F[3, 1] = M21.real
    F[3, 2] = M22.imag
    F[3, 3] = M22.real
    F[3, 4] = dp.imag
    if joint:
        # kappa column: d/dkappa of the map through a1, a4, a5 (all proportional to kappa)
        dtr = A1 + A5                       # d tau / d kappa (real)
        dkr = A1 + a3 * A4                  # d kap / d kappa
        ddr = A5 * kap + beta * dkr         # d delta / d kappa
        ds0r = -hh6 * ddr - hhh24 * (dtr * delta + tau * ddr)
        ds1r = hh6 * dtr + hhh24 * (2.0 * tau * dtr - ddr)
        dm0r = -h * (ds1r * delta + s1 * ddr)
        dm1r = h * (ds0r + ds1r * tau + s1 * dtr)
        dir_ = ((dm0r + dm1r * a1 + m1 * A1) * i0 - a3 * (dm1r * beta + m1 * A5) * p0
                + h * (ds0r + ds1r * a1 + s1 * A1) * bi)
        dpr = ((A4 * m1 + a4 * dm1r) * i0 + (dm0r + dm1r * beta + m1 * A5) * p0
               + h * (ds1r * a4 + s1 * A4) * bi)
        F[0, 5] = dir_.real
        F[1, 5] = dir_.imag
        F[2, 5] = dpr.real
        F[3, 5] = dpr.imag
    # P- = F P F^T + Q. Rows 4.. of F are those of the identity: T = F P needs only its rows
    # 0-3 computed (the others are P's), and P- = T F^T only its columns 0-3 (the others are
    # T's); the sums that are computed run over k ascending as the full product's, whose
    # other terms are exact zeros (the same bits as the full loops).
    for i in range(4):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += F[i, k] * P[k, j]
            T[i, j] = s
    for i in range(4, n):
        for j in range(n):
            T[i, j] = P[i, j]
    for i in range(n):
        for j in range(4):
            s = 0.0
            for k in range(n):
                s += T[i, k] * F[j, k]
            P[i, j] = s + Q[i, j]
        for j in range(4, n):
            P[i, j] = T[i, j] + Q[i, j]
    # update with y_k; PC = P- C^T is the first two columns of P- (T is free now: its rows
    # hold PC and the gain, no allocation per step)
    pc0 = T[0]
    pc1 = T[1]
    for i in range(n):
        pc0[i] = P[i, 0]
        pc1[i] = P[i, 1]
    if c[C_PHIMIN2] > 0.0 and p1.real * p1.real + p1.imag * p1.imag < c[C_PHIMIN2]:
        pc0[4] = 0.0                       # speed unobservable at zero flux (EKFParams.phi_min)
        pc1[4] = 0.0
        for i in range(n):
            if i != 4:
                P[4, i] = 0.0
                P[i, 4] = 0.0
    s11 = pc0[0] + c[C_R1]
    s12 = pc1[0]
    s21 = pc0[1]
    s22 = pc1[1] + c[C_R2]
    s12 = 0.5 * (s12 + s21)
    det = s11 * s22 - s12 * s12
    inv = 1.0 / det
    si11 = s22 * inv
    si12 = -s12 * inv
    si22 = s11 * inv
    na = y_alpha - i1.real
    nb = y_beta - i1.imag
    wa = si11 * na + si12 * nb             # S^-1 nu
    wb = si12 * na + si22 * nb
    k0 = T[2]
    k1 = T[3]
    for i in range(n):
        k0[i] = pc0[i] * si11 + pc1[i] * si12      # K = P- C^T S^-1
        k1[i] = pc0[i] * si12 + pc1[i] * si22
    hold = False
    if joint:
        power = w * c[C_KT] * (p1.real * i1.imag - p1.imag * i1.real)   # omega T_e, a priori
        hold = c[C_HOLD] > 0.0 or power < -c[C_PREGEN]
        if hold:
            pkk = P[5, 5]                  # consider parameter: its variance is kept
    for i in range(n):
        for j in range(n):
            P[i, j] -= k0[i] * pc0[j] + k1[i] * pc1[j]     # P- - K S K^T
    if hold:
        P[5, 5] = pkk
    for i in range(n):
        for j in range(i, n):
            v = (P[i, j] + P[j, i]) * 0.5
            P[i, j] = v
            P[j, i] = v
    x[0] = i1.real + (pc0[0] * wa + pc1[0] * wb)   # X- + K nu
    x[1] = i1.imag + (pc0[1] * wa + pc1[1] * wb)
    x[2] = p1.real + (pc0[2] * wa + pc1[2] * wb)
    x[3] = p1.imag + (pc0[3] * wa + pc1[3] * wb)
    x[4] = w + (pc0[4] * wa + pc1[4] * wb)
    if joint and not hold:
        r = r + (pc0[5] * wa + pc1[5] * wb)
        x[5] = c[C_RMIN] if r < c[C_RMIN] else c[C_RMAX] if r > c[C_RMAX] else r
    out[O_I1R] = i1.real
    out[O_I1I] = i1.imag
    out[O_NA] = na
    out[O_NB] = nb
    out[O_S11] = s11
    out[O_S12] = s12
    out[O_S22] = s22
    out[O_NIS] = na * wa + nb * wb
    out[O_P1R] = p1.real
    out[O_P1I] = p1.imag


@njit('void(f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], f8, f8, f8, f8, f8, f8, f8[:, ::1], '
      'f8[:, ::1], f8[::1])', cache=True)
def ekf_step(x, P, Q, c, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, F, T, out):
    """One EKF step in place: ``x`` (n) and ``P`` (n x n) from the posterior at t_{k-1} to the
    posterior at t_k (paper eq. 35-37; ekf.py module docstring). ``F``, ``T`` are n x n scratch
    arrays (F's rows 4.. must be those of the identity).

    n = 5: the paper's state. n = 6: x[5] = kappa, the resistance factor (Rs, Rr = kappa x
    nominal: a1, a4, a5 of ``c`` are the NOMINAL values, multiplied by kappa here), a
    random-walk state (joint estimation, ekf.py); its Jacobian column is the exact kappa
    derivative of the discrete map. While regenerating (a-priori omega T_e < -c[C_PREGEN]) or
    with c[C_HOLD] > 0, kappa is a consider parameter (Schmidt): its gain is zero and its
    variance is not reduced, its cross-covariances are updated as the optimal filter's.
    With n = 5, kappa = 1.0 and the arithmetic is that of the 5-state filter bit for bit."""
    if x.shape[0] == 6:
        _step(x, P, Q, c, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, F, T, out, 6)
    else:
        _step(x, P, Q, c, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, F, T, out, 5)
