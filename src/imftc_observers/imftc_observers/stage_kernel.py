"""Compiled observer stage: measurement selection, observer step, resistance adaptation.

Not in the paper (implementation, issue 9 item 5). One code path for the observer node, the
monolithic simulator and the fused loop (kernels.md): ``ObserverStage.step`` and the
observers' own ``step`` call these kernels, which call :func:`.lo_kernel.lo_step` /
:func:`.ekf_kernel.ekf_step` and :func:`resistance_step`. Expressions and their order are
those of the Python code they replace (numba without fastmath: bitwise-equal bags).

Layout of the observers' auxiliary array ``r`` (float64[R_LEN], both observers): the
resistance factor kappa (state), the hold flag and the step count (state), the adaptation
switch, its rate and clamp, the NOMINAL eq. 5 coefficients of the gradient (a1, a2, k_T) and
the nominal values of the constants that scale with kappa (``R_N0``..: LO a1, a4, a5, Ts Re
k_i, Ts k_phi_c; EKF a1, a4, a5).

Index array ``ix`` (int64[IX_LEN]) of the stage kernels: the field positions of the topics,
taken from the contract when the stage is built (never numba globals: tests/unit/
test_named_fields.py reorders the contract).

numba's cache (cache=True) keys a kernel's entry by ITS source file only; the callees
compiled into it (lo_step, ekf_step) are covered by the per-stamp cache directory of
imftc_common/jit_cache.py (a change of any kernel source gives a fresh cache).
"""
from __future__ import annotations

from imftc_common.jit import njit

from .ekf_kernel import ekf_step
from .lo_kernel import C_A1, C_A4, C_A5, C_KI_RE, C_KPHI_C, O_EI, O_EPS, O_ER, O_IPI, O_IPR
from .lo_kernel import O_PPI, O_PPR, S_W, lo_step
from . import ekf_kernel as E

P_REGEN = 1.0   # W: estimated mechanical power below -P_REGEN counts as regenerating
_S3 = 3.0 ** 0.5

# r[] indices (see the module docstring)
(R_KAPPA, R_HOLD, R_K, R_ADAPT, R_RATE, R_LO, R_HI, R_A1, R_A2, R_KT,
 R_N0, R_N1, R_N2, R_N3, R_N4) = range(15)
R_LEN = 15
# ix[] indices: CURRENT_MEASURED, VOLTAGE, FTC and ESTIMATE field positions
(X_M_A, X_M_B, X_M_Z, X_U_A, X_U_B, X_DET, X_PHASE, X_FN_A, X_FN_B, X_DN_A, X_DN_B,
 X_E_IA, X_E_IB, X_E_PA, X_E_PB, X_E_W, X_E_IPA, X_E_IPB) = range(18)
IX_LEN = 18


@njit('f8(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8)', cache=True)
def resistance_step(kappa, e_re, e_im, ip_re, ip_im, pp_re, pp_im, omega, a1, a2, k_T, rate,
                    lo, hi):
    """One step of the resistance-factor adaptation (base.resistance_step: the law, its
    source and its regeneration freeze are documented there). e = y - i_pred, i_pred and
    phi_pred the a-priori current and flux, a1, a2, k_T NOMINAL."""
    i_pred = complex(ip_re, ip_im)
    phi_pred = complex(pp_re, pp_im)
    if omega * k_T * (phi_pred.real * i_pred.imag - phi_pred.imag * i_pred.real) < -P_REGEN:
        return kappa                  # regenerating: frozen
    g = a1 * i_pred + a2 * phi_pred
    kappa += rate * (e_re * g.real + e_im * g.imag) / (g.real * g.real + g.imag * g.imag
                                                       + 100.0)
    return lo if kappa < lo else hi if kappa > hi else kappa


@njit('UniTuple(f8, 2)(f8, f8, f8, i8)', cache=True)
def two_sensor_current(i_alpha, i_beta, i_zero, phase):
    """(i_alpha, i_beta) from the two healthy phase sensors when sensor `phase` (1-3 = a-c)
    is isolated (not in the paper; issue 8). The sensor readings are m_x = inverse Clarke
    (i_alpha, i_beta) + i_zero; the star connection gives the third current as minus the sum
    of the two others."""
    m_a = i_alpha + i_zero
    m_b = -0.5 * i_alpha + 0.5 * _S3 * i_beta + i_zero
    m_c = -0.5 * i_alpha - 0.5 * _S3 * i_beta + i_zero
    if phase == 1:
        m_a = -(m_b + m_c)
    elif phase == 2:
        m_b = -(m_a + m_c)
    else:
        m_c = -(m_a + m_b)
    return m_a, (m_b - m_c) / _S3


# -- Luenberger observer -------------------------------------------------------------------
@njit('void(f8[::1], f8[::1], f8)', cache=True)
def lo_set_r_factor(c, r, kappa):
    """Rs, Rr = kappa x nominal: a1, a4, a5 and both gains are proportional to kappa."""
    c[C_A1] = r[R_N0] * kappa
    c[C_A4] = r[R_N1] * kappa
    c[C_A5] = r[R_N2] * kappa
    c[C_KI_RE] = r[R_N3] * kappa
    c[C_KPHI_C] = r[R_N4] * kappa
    r[R_KAPPA] = kappa


@njit('void(f8[::1], f8[::1], f8[::1], f8, f8, f8, f8, f8, f8, f8[::1])', cache=True)
def lo_observer_step(s, c, r, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, out):
    """LuenbergerObserver.step: lo_step, then the resistance factor (unless held)."""
    lo_step(s, c, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, out)
    if r[R_ADAPT] != 0.0 and r[R_HOLD] == 0.0:
        lo_set_r_factor(c, r, resistance_step(
            r[R_KAPPA], out[O_ER], out[O_EI], out[O_IPR], out[O_IPI], out[O_PPR], out[O_PPI],
            s[S_W], r[R_A1], r[R_A2], r[R_KT], r[R_RATE], r[R_LO], r[R_HI]))
    r[R_K] += 1.0


# -- extended Kalman filter ----------------------------------------------------------------
@njit('void(f8[::1], f8[::1], f8)', cache=True)
def ekf_set_r_factor(c, r, kappa):
    """Rs, Rr = kappa x nominal: a1, a4, a5 (and kap, ddel) are proportional to kappa."""
    c[E.C_A1] = r[R_N0] * kappa
    c[E.C_A4] = r[R_N1] * kappa
    c[E.C_A5] = r[R_N2] * kappa
    r[R_KAPPA] = kappa


@njit('void(f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], '
      'f8, f8, f8, f8, f8, f8, f8[::1])', cache=True)
def ekf_observer_step(x, P, Q, c, F, T, r, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta,
                      out):
    """ExtendedKalmanFilter.step: ekf_step (with joint kappa, EKFParams.q_r, the factor is
    its state x[5], held while r[R_HOLD]), then the dual law's resistance factor (unless held
    or off), driven by the innovation at the prior's speed (random walk: the prediction's)."""
    w_prior = x[4]
    c[E.C_HOLD] = r[R_HOLD]          # joint kappa (x[5]): held like the dual law's kappa
    ekf_step(x, P, Q, c, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, F, T, out)
    if r[R_ADAPT] != 0.0 and r[R_HOLD] == 0.0:
        ekf_set_r_factor(c, r, resistance_step(
            r[R_KAPPA], out[E.O_NA], out[E.O_NB], out[E.O_I1R], out[E.O_I1I], out[E.O_P1R],
            out[E.O_P1I], w_prior, r[R_A1], r[R_A2], r[R_KT], r[R_RATE], r[R_LO], r[R_HI]))
    r[R_K] += 1.0


# -- the observer stage (ObserverStage.jit_step) -------------------------------------------
@njit(cache=True, inline='always')
def _measurement(meas, ftc, ix, r):
    """The FTC-corrected measurement of this sample and the hold flag (ObserverStage)."""
    r[R_HOLD] = 1.0 if ftc[ix[X_DET]] > 0.5 else 0.0     # FTC 'detected' (Observer docstring)
    phase = int(ftc[ix[X_PHASE]])
    if phase:
        return two_sensor_current(meas[ix[X_M_A]], meas[ix[X_M_B]], meas[ix[X_M_Z]], phase)
    return meas[ix[X_M_A]] - ftc[ix[X_FN_A]], meas[ix[X_M_B]] - ftc[ix[X_FN_B]]


@njit('void(f8[::1], f8[::1], f8[::1], f8[::1], i8[::1], f8[::1], f8[::1], f8[::1], '
      'f8[::1])', cache=True)
def lo_stage_step(meas, volt, ftc, est, ix, s, c, r, out):
    """ObserverStage.jit_step with the LO: measured(k), voltage(k-1), ftc(k-1) -> estimate."""
    y_a, y_b = _measurement(meas, ftc, ix, r)
    lo_observer_step(s, c, r, y_a, y_b, volt[ix[X_U_A]], volt[ix[X_U_B]], ftc[ix[X_DN_A]],
                     ftc[ix[X_DN_B]], out)
    est[ix[X_E_IA]] = s[0]
    est[ix[X_E_IB]] = s[1]
    est[ix[X_E_PA]] = s[2]
    est[ix[X_E_PB]] = s[3]
    est[ix[X_E_W]] = s[4]
    est[ix[X_E_IPA]] = out[O_IPR]
    est[ix[X_E_IPB]] = out[O_IPI]


@njit('void(f8[::1], f8[::1], f8[::1], f8[::1], i8[::1], f8[::1], f8[:, ::1], f8[:, ::1], '
      'f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[::1])', cache=True)
def ekf_stage_step(meas, volt, ftc, est, ix, x, P, Q, c, F, T, r, out):
    """ObserverStage.jit_step with the EKF: measured(k), voltage(k-1), ftc(k-1) -> estimate."""
    y_a, y_b = _measurement(meas, ftc, ix, r)
    ekf_observer_step(x, P, Q, c, F, T, r, y_a, y_b, volt[ix[X_U_A]], volt[ix[X_U_B]],
                      ftc[ix[X_DN_A]], ftc[ix[X_DN_B]], out)
    est[ix[X_E_IA]] = x[0]
    est[ix[X_E_IB]] = x[1]
    est[ix[X_E_PA]] = x[2]
    est[ix[X_E_PB]] = x[3]
    est[ix[X_E_W]] = x[4]
    est[ix[X_E_IPA]] = out[E.O_I1R]
    est[ix[X_E_IPB]] = out[E.O_I1I]
