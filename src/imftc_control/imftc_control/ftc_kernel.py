"""Compiled per-sample FTC (paper eq. 8-11, 39-43, with the additions of imftc_control.ftc).

Not in the paper (implementation, issue 9 item 5). ``FaultTolerance.step/hold`` and the
controller kernel (imftc_control.controller_kernel) call these, so the controller node, the
monolithic simulator and the fused loop run one code path. numba without fastmath; the
expressions and their order are those of the Python code they replace (bitwise equal bags),
with these points of care:

* the matrix-vector products of the exosystem estimators are loops summing over the inner
  index in ascending order (the numpy code before them used OpenBLAS, tests/unit/
  test_ftc_kernel.py compares with a numpy transcription to 1e-12);
* ``x ** 2`` of the isolation score is CPython's ``pow(x, 2.0)`` (libm), which differs from
  ``x * x`` in the last bit for ~0.1 % of the arguments (measured), and numba would turn a
  literal exponent into a multiplication: the exponent 2.0 is read from the constant array
  (C_TWO), so the compiled code calls the same libm pow;
* Python's ``max(a, b)``/``min(a, b)`` keep the first argument unless the second is strictly
  larger/smaller, and ``min(range(3), key=...)`` the first minimum: written out as such.

State lives in arrays owned by FaultTolerance (layout: the F_*/FI_*/S_*/SI_* positions below;
these are this module's own layouts, not contract fields). ftc.frequencies_hz: auto needs the
spectral tone identification (numpy FFT, Python): the step returns EV_IDENTIFY before it hands
the fault measurement to the estimator, having saved its progress (SI_RESUME); Python runs
AutoHarmonicEstimator.identify (which may rebuild the estimator's arrays in place) and calls
the step again, which resumes there.

Signatures are given: compiled (or loaded from numba's on-disk cache) at import.
"""
from __future__ import annotations

import math

from imftc_common.jit import njit

# fc: float constants
(F_A1, F_A2, F_A3, F_P, F_G, F_TS, F_THRESHOLD, F_ZTHR, F_GAMMA_R, F_ISO_PRE_THR, F_H,
 F_HALF_ZTHR, F_TWO_PI_TS, F_TWO) = range(14)
F_LEN = 14
# ic: int constants
(FI_N_CONFIRM, FI_ISO_STEPS, FI_ENABLED, FI_AUTO, FI_KIND, FI_CLASS, FI_CLASS_MODE, FI_N_WIN,
 FI_N_REFINE, FI_N_MAX, FI_MAX_TONES) = range(11)
FI_LEN = 11
KIND_HARMONIC, KIND_PHASOR = 0, 1         # ic[FI_KIND]
CLASS_SENSOR, CLASS_DYNAMICS = 0, 1       # ic[FI_CLASS]
# fs: float state
(S_KAPPA, S_A2, S_AD, S_BD, S_SENS_A, S_SENS_B, S_RESIDUAL, S_IM_A, S_IM_B, S_W_A, S_W_B,
 S_YP_A, S_YP_B, S_FH_A, S_FH_B, S_FN_A, S_FN_B, S_DN_A, S_DN_B, S_UAD_A, S_UAD_B,
 S_ISO_SC, _S_ISO_SC1, _S_ISO_SC2, S_ISO_ZERO, S_F_STATOR, S_Z_A, S_Z_B, S_THL,
 S_XP) = range(30)
S_FREQ = S_XP + 5                         # identified tones (auto), max_tones of them
# si: int state
(SI_COUNT, SI_COUNT0, SI_DETECTED, SI_PHASE, SI_ISO_N, SI_HAS_XPREV, SI_PRE_POS, SI_PRE_CNT,
 SI_COLLECTING, SI_SINCE, SI_BUF_POS, SI_BUF_CNT, SI_N_EST, SI_HAS_FSTATOR, SI_RESUME,
 SI_ACTIVE, SI_NFREQS) = range(17)
SI_LEN = 17
EV_IDENTIFY = 1                           # event code: run the tone identification

_ARR = 'f8[::1]'
_MAT = 'f8[:, ::1]'


@njit(f'void({_MAT}, {_MAT}, {_ARR}, {_ARR}, f8, i8, f8, f8, {_ARR}, {_ARR})', cache=True)
def harmonic_update(psi, M, PL, Theta, thl, n, z_alpha, z_beta, tmp, out):
    """HarmonicFaultEstimator.step on the first n states (psi: 2 x >= n, a-priori per channel),
    in place: out = (f_k|k alpha, beta, f_k+1|k alpha, beta); thl = Theta L,
    M = Phi (I - L Theta), PL = Phi L; tmp: scratch of >= n."""
    for ch in range(2):
        z = z_alpha if ch == 0 else z_beta
        prior = 0.0
        for k in range(n):
            prior += psi[ch, k] * Theta[k]
        out[ch] = prior + (z - prior) * thl
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += psi[ch, k] * M[i, k]
            tmp[i] = s + z * PL[i]
        nxt = 0.0
        for i in range(n):
            psi[ch, i] = tmp[i]
            nxt += tmp[i] * Theta[i]
        out[2 + ch] = nxt


@njit(f'void({_ARR}, {_MAT}, {_MAT}, {_MAT}, f8, f8, {_ARR}, {_ARR})', cache=True)
def phasor_update(psi, L, Phi, H, z_alpha, z_beta, post, out):
    """PhasorFaultEstimator.step in place on psi (n, a-priori): out as harmonic_update;
    post: scratch of n."""
    n = psi.shape[0]
    h0 = 0.0
    h1 = 0.0
    for k in range(n):
        h0 += H[0, k] * psi[k]
        h1 += H[1, k] * psi[k]
    e0 = z_alpha - h0
    e1 = z_beta - h1
    for i in range(n):
        post[i] = psi[i] + (L[i, 0] * e0 + L[i, 1] * e1)
    for r in range(2):
        s = 0.0
        for k in range(n):
            s += H[r, k] * post[k]
        out[r] = s
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += Phi[i, k] * post[k]
        psi[i] = s
    for r in range(2):
        s = 0.0
        for k in range(n):
            s += H[r, k] * psi[k]
        out[2 + r] = s


@njit(f'void(f8, {_ARR}, {_ARR})', cache=True)
def set_kappa(kappa, fc, fs):
    """FaultTolerance._set_kappa: a1, a2 scale with kappa; exact ZOH of di/dt = a1 i + w."""
    a1 = fc[F_A1] * kappa
    fs[S_KAPPA] = kappa
    fs[S_A2] = fc[F_A2] * kappa
    Ad = math.exp(a1 * fc[F_TS])
    fs[S_AD] = Ad
    fs[S_BD] = (Ad - 1.0) / a1


@njit(f'void(f8, f8, {_ARR}, {_ARR}, {_ARR})', cache=True)
def _adapt_kappa(r_a, r_b, x, fc, fs):
    """Output-error gradient on the model's resistance factor (not in the paper; the
    sensitivity method of parameter estimation for fault detection, Isermann, Automatica
    20(4) 1984): s = d i_model/d kappa obeys s+ = Ad s + Bd (a1 i_model + a2 phi_hat)
    (nominal a1, a2: every resistance term scales with kappa), the residual is ~ dkappa s,
    and kappa += gamma_r Ts Re(r s)/(|s|^2 + s0^2), s0 = 0.1 A, removes dkappa at the rate
    gamma_r whatever the current level. Called before the detection latch, with the
    residual of this sample (r has not yet seen the new kappa)."""
    m_a = fs[S_IM_A]
    m_b = fs[S_IM_B]
    Ad = fs[S_AD]
    Bd = fs[S_BD]
    s_a = Ad * fs[S_SENS_A] + Bd * (fc[F_A1] * m_a + fc[F_A2] * x[2])
    s_b = Ad * fs[S_SENS_B] + Bd * (fc[F_A1] * m_b + fc[F_A2] * x[3])
    fs[S_SENS_A] = s_a
    fs[S_SENS_B] = s_b
    k = fs[S_KAPPA] + (fc[F_GAMMA_R] * fc[F_TS] * (r_a * s_a + r_b * s_b)
                       / (s_a * s_a + s_b * s_b + 0.01))
    lo = k if k > 0.5 else 0.5          # max(0.5, k)
    set_kappa(lo if lo < 3.0 else 3.0, fc, fs)   # min(3.0, .)


@njit(f'void(f8, f8, f8, f8, f8, {_ARR}, {_ARR}, i8[::1], i8[::1], {_MAT})', cache=True)
def _isolate(y_a, y_b, y_0, m_a, m_b, fc, fs, ic, si, pre):
    """Which phase sensor (not in the paper; issue 8). Per phase x, d_x = sensor reading
    - model phase current (inverse Clarke of the current model; the readings are inverse
    Clarke of (y_a, y_b) + i_0). A fault on sensor x alone gives d_x = e_x = 3 i_0 and
    d_y = model error on the two others, so the score of hypothesis x,
    (d_x - 3 i_0)^2 + sum_{y != x} d_y^2, summed over isolation_window, is smallest for the
    faulty sensor: the zero sequence says THAT one sensor is wrong and by how much, the
    model residual says WHICH. If the mean |i_0| stays below zero_threshold / 2 the fault
    is common to the three sensors (the paper's alpha-beta fault): no phase, the
    exosystem path.

    pre: ring of the ISO_PRE_SAMPLES score triples before detection (oldest at SI_PRE_POS
    once full): the samples before detection that already carry a zero sequence. The
    observer starts to explain the measured (faulty) current as soon as the fault appears,
    and the current model it drives follows: the phase pattern fades (fully absorbed, every
    d_x = i_0 and the hypotheses tie). A fault that grows from zero (a harmonic, a stuck
    sensor) is detected late, so its earliest samples are the informative ones."""
    h = fc[F_H]
    ra = y_a - m_a
    rb = y_b - m_b
    d0 = ra + y_0
    d1 = (-0.5 * ra + h * rb) + y_0
    d2 = (-0.5 * ra - h * rb) + y_0
    e = 3.0 * y_0
    sq = d0 * d0 + d1 * d1 + d2 * d2
    two = fc[F_TWO]
    s0 = math.pow(d0 - e, two) + sq - d0 * d0
    s1 = math.pow(d1 - e, two) + sq - d1 * d1
    s2 = math.pow(d2 - e, two) + sq - d2 * d2
    iso_n = si[SI_ISO_N]
    n_pre = pre.shape[0]
    if iso_n < 0:
        if abs(y_0) > fc[F_ISO_PRE_THR]:
            p = si[SI_PRE_POS]
            pre[p, 0] = s0
            pre[p, 1] = s1
            pre[p, 2] = s2
            si[SI_PRE_POS] = (p + 1) % n_pre
            if si[SI_PRE_CNT] < n_pre:
                si[SI_PRE_CNT] += 1
        else:
            si[SI_PRE_POS] = 0
            si[SI_PRE_CNT] = 0
        return
    if iso_n == 0:
        cnt = si[SI_PRE_CNT]
        first = si[SI_PRE_POS] if cnt == n_pre else 0
        for j in range(cnt):
            p = (first + j) % n_pre
            for x in range(3):
                fs[S_ISO_SC + x] += pre[p, x]
    fs[S_ISO_SC] += s0
    fs[S_ISO_SC + 1] += s1
    fs[S_ISO_SC + 2] += s2
    fs[S_ISO_ZERO] += abs(y_0)
    iso_n += 1
    si[SI_ISO_N] = iso_n
    if iso_n >= ic[FI_ISO_STEPS]:
        if fs[S_ISO_ZERO] / iso_n > fc[F_HALF_ZTHR]:
            best = 0
            for x in range(1, 3):
                if fs[S_ISO_SC + x] < fs[S_ISO_SC + best]:
                    best = x
            si[SI_PHASE] = 1 + best
        si[SI_ISO_N] = -1


@njit(f'i8(f8, f8, f8, {_ARR}, b1, {_ARR}, i8[::1], {_ARR}, i8[::1], {_MAT}, c16[::1])',
      cache=True)
def ftc_step_a(y_a, y_b, y_0, x, armed, fc, ic, fs, si, pre, buf):
    """First part of FaultTolerance.step, up to the fault measurement z of the estimator
    (saved in fs[S_Z_A], fs[S_Z_B]; the reconfiguration switch in si[SI_ACTIVE]).
    Returns EV_IDENTIFY (progress saved, SI_RESUME set) when the tone identification is due
    before the estimator may take z, else 0."""
    Ad = fs[S_AD]
    Bd = fs[S_BD]
    a2 = fs[S_A2]
    a3 = fc[F_A3]
    p = fc[F_P]
    # back-EMF at both ends of the period (trapezoid), FaultTolerance._emf
    w_e = p * x[4]
    e1a = a2 * x[2] + a3 * w_e * x[3]
    e1b = a2 * x[3] - a3 * w_e * x[2]
    if si[SI_HAS_XPREV] != 0:
        w_e0 = p * fs[S_XP + 4]
        e0a = a2 * fs[S_XP + 2] + a3 * w_e0 * fs[S_XP + 3]
        e0b = a2 * fs[S_XP + 3] - a3 * w_e0 * fs[S_XP + 2]
    else:
        e0a = e1a
        e0b = e1b
    w_a = fs[S_W_A] + 0.5 * (e0a + e1a)
    w_b = fs[S_W_B] + 0.5 * (e0b + e1b)
    # open-loop model (both fault classes): residual and detection, eq. 39
    m_a = Ad * fs[S_IM_A] + Bd * w_a
    m_b = Ad * fs[S_IM_B] + Bd * w_b
    fs[S_IM_A] = m_a
    fs[S_IM_B] = m_b
    r_a = y_a - m_a
    r_b = y_b - m_b
    residual = abs(r_a) + abs(r_b)
    fs[S_RESIDUAL] = residual
    if fc[F_GAMMA_R] > 0 and si[SI_DETECTED] == 0:
        _adapt_kappa(r_a, r_b, x, fc, fs)
    zthr = fc[F_ZTHR]
    auto = ic[FI_AUTO] != 0
    if si[SI_DETECTED] == 0:
        si[SI_COUNT] = si[SI_COUNT] + 1 if (armed and residual > fc[F_THRESHOLD]) else 0
        if zthr > 0:
            si[SI_COUNT0] = si[SI_COUNT0] + 1 if (armed and abs(y_0) > zthr) else 0
        det = si[SI_COUNT] >= ic[FI_N_CONFIRM] or si[SI_COUNT0] >= ic[FI_N_CONFIRM]
        si[SI_DETECTED] = 1 if det else 0
        if det and zthr > 0:
            si[SI_ISO_N] = 0
        if det and auto:                  # AutoHarmonicEstimator.start
            si[SI_COLLECTING] = 1
            si[SI_BUF_POS] = 0
            si[SI_BUF_CNT] = 0
            si[SI_SINCE] = 0
    detected = si[SI_DETECTED] != 0
    if zthr > 0 and (si[SI_ISO_N] >= 0 or not detected):
        _isolate(y_a, y_b, y_0, m_a, m_b, fc, fs, ic, si, pre)
    if auto:                              # FaultTolerance._stator_frequency
        if si[SI_HAS_XPREV] != 0:
            cross = fs[S_XP + 2] * x[3] - fs[S_XP + 3] * x[2]
            dot = fs[S_XP + 2] * x[2] + fs[S_XP + 3] * x[3]
            fs[S_F_STATOR] = math.atan2(cross, dot) / fc[F_TWO_PI_TS]
            si[SI_HAS_FSTATOR] = 1
        else:
            si[SI_HAS_FSTATOR] = 0
    active = (ic[FI_ENABLED] != 0 and detected and si[SI_ISO_N] < 0 and si[SI_PHASE] == 0)
    si[SI_ACTIVE] = 1 if active else 0
    if ic[FI_CLASS] == CLASS_SENSOR:
        z_a = r_a
        z_b = r_b
    else:                                 # DynamicsFaultClass: Ad, Bd after the kappa update
        p_a = y_a - (fs[S_AD] * fs[S_YP_A] + fs[S_BD] * w_a)
        p_b = y_b - (fs[S_AD] * fs[S_YP_B] + fs[S_BD] * w_b)
        z_a = fs[S_DN_A] + p_a / fc[F_TS]
        z_b = fs[S_DN_B] + p_b / fc[F_TS]
    fs[S_Z_A] = z_a
    fs[S_Z_B] = z_b
    if auto and si[SI_COLLECTING] != 0:   # AutoHarmonicEstimator.step: record the residual
        n_max = buf.shape[0]
        pos = si[SI_BUF_POS]
        buf[pos] = complex(z_a, z_b)
        si[SI_BUF_POS] = (pos + 1) % n_max
        if si[SI_BUF_CNT] < n_max:
            si[SI_BUF_CNT] += 1
        si[SI_SINCE] += 1
        due = ic[FI_N_REFINE] if si[SI_NFREQS] > 0 else ic[FI_N_WIN]
        if si[SI_SINCE] >= due:
            si[SI_SINCE] = 0
            si[SI_RESUME] = 1
            return EV_IDENTIFY
    return 0


@njit(f'void(f8, f8, {_ARR}, i8[::1], {_ARR}, i8[::1], {_MAT}, {_MAT}, {_ARR}, {_ARR}, '
      f'{_ARR}, {_ARR}, {_MAT}, {_MAT}, {_MAT}, {_ARR}, {_ARR})', cache=True)
def ftc_step_b(y_a, y_b, fc, ic, fs, si, psi, M, PL, Theta, tmp, ppsi, pL, pPhi, pH, ppost,
               eo):
    """Second part of FaultTolerance.step: the estimator on z and the fault class's
    reconstruct (sensor: measurement correction f_next; dynamics: eq. 43 u_ad, d_next)."""
    si[SI_RESUME] = 0
    z_a = fs[S_Z_A]
    z_b = fs[S_Z_B]
    active = si[SI_ACTIVE] != 0
    if ic[FI_KIND] == KIND_PHASOR:
        phasor_update(ppsi, pL, pPhi, pH, z_a, z_b, ppost, eo)
    elif si[SI_N_EST] > 0:
        harmonic_update(psi, M, PL, Theta, fs[S_THL], si[SI_N_EST], z_a, z_b, tmp, eo)
    else:                                 # auto, nothing identified and no offset state
        for j in range(4):
            eo[j] = 0.0
    fs[S_FH_A] = eo[0]
    fs[S_FH_B] = eo[1]
    if ic[FI_CLASS] == CLASS_SENSOR:
        if active:
            fs[S_FN_A] = eo[2]
            fs[S_FN_B] = eo[3]
        else:
            fs[S_FN_A] = 0.0
            fs[S_FN_B] = 0.0
        fs[S_YP_A] = y_a - fs[S_FN_A]
        fs[S_YP_B] = y_b - fs[S_FN_B]
    else:
        if active:
            na = eo[2]
            nb = eo[3]
            fs[S_DN_A] = na
            fs[S_DN_B] = nb
            fs[S_UAD_A] = -na / fc[F_G]           # eq. 43
            fs[S_UAD_B] = -nb / fc[F_G]
        else:
            fs[S_DN_A] = 0.0
            fs[S_DN_B] = 0.0
            fs[S_UAD_A] = 0.0
            fs[S_UAD_B] = 0.0
        fs[S_YP_A] = y_a
        fs[S_YP_B] = y_b


@njit(f'i8(f8, f8, f8, {_ARR}, b1, {_ARR}, i8[::1], {_ARR}, i8[::1], {_MAT}, c16[::1], '
      f'{_MAT}, {_MAT}, {_ARR}, {_ARR}, {_ARR}, {_ARR}, {_MAT}, {_MAT}, {_MAT}, {_ARR}, {_ARR})',
      cache=True)
def ftc_step(y_a, y_b, y_0, x, armed, fc, ic, fs, si, pre, buf, psi, M, PL, Theta, tmp, ppsi,
             pL, pPhi, pH, ppost, eo):
    """FaultTolerance.step: residual, detection, isolation, estimator, reconfiguration.
    Returns an event code (see the module doc) or 0 (step done)."""
    if si[SI_RESUME] == 0:
        code = ftc_step_a(y_a, y_b, y_0, x, armed, fc, ic, fs, si, pre, buf)
        if code != 0:
            return code
    ftc_step_b(y_a, y_b, fc, ic, fs, si, psi, M, PL, Theta, tmp, ppsi, pL, pPhi, pH, ppost, eo)
    return 0


@njit(f'void({_ARR}, f8, f8, {_ARR}, {_ARR}, i8[::1])', cache=True)
def ftc_hold(x, u_a, u_b, fc, fs, si):
    """FaultTolerance.hold: the voltage applied over [t_k, t_k+1] (eq. 43 part included), the
    disturbance the model assumes (d_next) and the estimate at t_k."""
    g = fc[F_G]
    fs[S_W_A] = g * u_a + fs[S_DN_A]
    fs[S_W_B] = g * u_b + fs[S_DN_B]
    for j in range(5):
        fs[S_XP + j] = x[j]
    si[SI_HAS_XPREV] = 1


@njit(f'void({_ARR}, i8[::1], i8, {_ARR}, i8[::1], {_ARR}, i8[::1])', cache=True)
def ftc_values(out, pos, base, fc, ic, fs, si):
    """DriveController.ftc_values: the /control/ftc record, field j at out[pos[base + j]]
    (j in the order residual, detected, f_hat a/b, f_next a/b, d_next a/b, u_ad a/b, mode,
    phase, f1..f4_hz)."""
    enabled = ic[FI_ENABLED] != 0
    detected = si[SI_DETECTED] != 0
    out[pos[base]] = fs[S_RESIDUAL]
    out[pos[base + 1]] = 1.0 if detected else 0.0
    for j in range(8):                    # f_hat, f_next, d_next, u_ad: contiguous in fs
        out[pos[base + 2 + j]] = fs[S_FH_A + j]
    if not (detected and enabled):
        mode = 0
    elif si[SI_PHASE] != 0:
        mode = 3
    else:
        mode = ic[FI_CLASS_MODE]
    out[pos[base + 10]] = float(mode)
    out[pos[base + 11]] = float(si[SI_PHASE] if enabled else 0)
    nf = si[SI_NFREQS]
    for j in range(4):
        out[pos[base + 12 + j]] = fs[S_FREQ + j] if j < nf else 0.0


@njit(f'void({_MAT}, {_MAT}, {_ARR}, {_ARR}, f8, i8, c16[::1], {_ARR}, {_ARR})', cache=True)
def harmonic_replay(psi, M, PL, Theta, thl, n, zs, tmp, out):
    """harmonic_update on each z of a record in turn (zs: z_alpha + j z_beta, oldest first)."""
    for j in range(zs.shape[0]):
        z = zs[j]
        harmonic_update(psi, M, PL, Theta, thl, n, z.real, z.imag, tmp, out)
