"""Fault detection, reconstruction and reconfiguration (paper section 5, eq. 39-43).

What the paper gives and what we do (docs/ftc.md has the full argument):

* Residual, eq. 39: ``e = |i_a - i_hat_a| + |i_b - i_hat_b|``. We take i = the raw measured
  current and i_hat = the observer's *a-priori* one-step prediction (the innovation), because the
  a-posteriori estimate has already been pulled towards the (possibly faulty) measurement.
  Detection: e above a threshold for ``n_confirm`` consecutive samples, then latched.
* Reconstruction, eq. 41-42: the paper's static law ``f_hat = -Gamma tanh(z_y)`` is a
  high-gain sliding-mode style approximation whose estimate lags and is biased for a harmonic
  fault. The paper itself states that the fault is harmonic with KNOWN frequencies (eq. 6-11,
  exosystem eq. 8-9), so we reconstruct it with an observer of that exosystem: per current
  channel, psi_{k+1} = Phi psi_k with Phi = blockdiag(1, R(w_1 Ts), ..., R(w_n Ts)) (an optional
  DC state catches offsets), f = Theta psi (eq. 10-11), and a steady-state Kalman gain
  (``phasor: true``: ONE exosystem shared by both channels, f_a = A sin, f_b = A cos as eq. 7
  writes it, i.e. a single negative-sequence phasor per tone, see PhasorFaultEstimator). It is
  driven by a *fault measurement* z_k:
    - sensor faults (eq. 6):      z_k = y_k - i_pred_k (the fault shows directly in the current),
    - dynamics faults (eq. 1):    z_k = d_{k-1} + (y_k - i_pred_k)/Ts, where d_{k-1} is the
      estimate the observer already used over [t_{k-1}, t_k]: the one-step prediction error is
      Ts times what the model still misses.
* Reconfiguration: sensor faults -> the predicted fault f_next is subtracted from the next
  measurement before the observer uses it (measurement correction); dynamics faults -> eq. 43,
  u_ad = -f_hat/g with g = 1/(sigma Ls), and the observer is told d = f_hat so that its model
  matches the compensated plant. Both act only after detection (active FTC), and only when FTC
  is enabled; with FTC off the residual and detection still run (monitoring only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imftc_common import contract as C
from imftc_common.checks import is_finite_number
from . import ftc_kernel as K



@dataclass(frozen=True)
class FTCParams:
    """FTC configuration (scenario section ``ftc``)."""

    enabled: bool = True
    fault_class: str = 'sensor'         # which fault class the reconstruction is designed for
    threshold: float = 0.3              # A, on the eq. 39 residual
    n_confirm: int = 5                  # consecutive samples above threshold before latching
    frequencies_hz: tuple = (20.0,)     # known fault frequencies (eq. 9), or 'auto'
    # 'auto' (issue 8): the frequencies are not known; after detection up to max_tones tones
    # are identified from the residual (AutoHarmonicEstimator: a spectral estimate over the
    # first ident_window seconds after detection, refined every IDENT_REFINE_PERIOD on the
    # last second) and the exosystem estimator is built on them. 0.2 s: until the first
    # identification the fault acts uncompensated, and with 0.25 s that interval was 60 % of
    # the EKF's fault-induced deviation; 0.1-0.15 s put the LO's first tones 2-7 % off (the
    # Hann main lobe, 4/T wide, then reaches the observer-error lines), measured in docs/ftc.md.
    max_tones: int = 2
    ident_window: float = 0.2           # s
    tone_min_amplitude: float = 0.1     # A: weaker spectral peaks are not taken as fault tones
    include_dc: bool = True             # estimate an offset too
    # phasor: one exosystem shared by the two channels, as the paper writes the fault (eq. 7:
    # F_1 = sum A sin(w t + phi), F_2 = sum A cos(w t + phi)): each tone is ONE rotating phasor
    # (negative sequence, f_a + j f_b = A j e^{-j(w t + phi)}), with f_a, f_b its two states and
    # both channels measuring it. False: two independent per-channel exosystems, which also
    # carry the opposite-sequence image of each tone (+15, +35 Hz), where nothing of the fault
    # lives but where the observer's speed adaptation closes a loop (docs/ftc.md).
    phasor: bool = False
    q: float = 1.0e-3                   # exosystem process noise (per state, per step)
    r: float = 1.0                      # fault-measurement noise (relative)
    # Resistance factor of the current model (1/s, 0: off = nominal Rs, Rr): before detection
    # the model's Rs = Rr x kappa follows the plant by a normalised output-error gradient
    # (FaultTolerance._adapt_kappa), so a resistance mismatch does not become a residual
    # (issue 8: Rs = Rr x 1.5 through zero speed fired the 0.3 A threshold, x2 gave ~1 A at
    # standstill). Frozen at detection: from then on the residual holds the fault.
    gamma_r: float = 0.0
    # Detection is armed once the flux reference has been constant and non-zero for arm_delay
    # seconds (DriveController): during the magnetisation at standstill the observers converge
    # from a cold start and with a resistance mismatch their flux/speed (hence the current
    # model) is off by more than the threshold for ~0.2 s (LO, Rs = Rr x 0.7: 0.4 A at 0.1-0.3 s
    # with the flux 8 % low), a false alarm that then latches the FTC onto a fault that does
    # not exist. The residual, its record and the kappa adaptation run regardless.
    arm_delay: float = 0.0
    # Phase-sensor faults (issue 8): the three sensors of the star-connected machine must sum
    # to zero; their zero sequence i_0 (/motor/current_measured z) above zero_threshold for
    # n_confirm samples is a detection too, and after detection the faulty phase is isolated
    # over isolation_window (FaultTolerance._isolate) and the drive runs on the two healthy
    # sensors (mode two_sensors). 0 = off (the paper: alpha-beta faults only).
    zero_threshold: float = 0.0         # A
    isolation_window: float = 1.0e-3    # s
    # Bandwidth rule for q/r (the gain only depends on the ratio): the estimator must pass the
    # fault tones and NOT the stator fundamental, where the observer's own model error lives.
    # The current model is driven by the observer's flux/speed; an observer that "explains" a
    # correction error by a speed/flux error (the LO's fast PI adaptation does, ~10 rad/s per A)
    # makes the model reproduce it at the fundamental; if the estimator passes that, the
    # correction feeds the observer its own prediction (it goes blind) and the loop drifts.
    # Gain of z -> f_next at 25.5 Hz (80 rad/s) with tones 15/35 Hz: q=1e-3: 0.77, 1e-5: 0.15,
    # 1e-6: 0.05 (time constant ~0.3 s). paper.yaml uses 1e-6 (LO-FTC diverged at 1e-3, 1e-5);
    # the dynamics class, whose measurement is a 1/Ts-amplified difference, needs 1e-7.

    def validate(self, prefix: str = 'ftc') -> None:
        if self.fault_class not in FAULT_CLASSES:
            raise ValueError(f'{prefix}.fault_class: expected one of {tuple(FAULT_CLASSES)}, '
                             f'got {self.fault_class!r}')
        if not (is_finite_number(self.threshold) and self.threshold > 0):
            raise ValueError(f'{prefix}.threshold: must be > 0, got {self.threshold!r}')
        if not (isinstance(self.n_confirm, int) and self.n_confirm >= 1):
            raise ValueError(f'{prefix}.n_confirm: must be an integer >= 1')
        if isinstance(self.frequencies_hz, str):
            if self.frequencies_hz != 'auto':
                raise ValueError(f"{prefix}.frequencies_hz: expected a list of Hz or 'auto', "
                                 f'got {self.frequencies_hz!r}')
            if not (isinstance(self.max_tones, int) and not isinstance(self.max_tones, bool)
                    and self.max_tones >= 1):
                raise ValueError(f'{prefix}.max_tones: must be an integer >= 1 with '
                                 f"frequencies_hz: auto, got {self.max_tones!r}")
            if self.phasor:
                raise ValueError(f'{prefix}.phasor: not available with frequencies_hz: auto '
                                 '(the identified tones may be of either sequence)')
            if not (is_finite_number(self.ident_window) and 0.05 <= self.ident_window <= 1.0):
                raise ValueError(f'{prefix}.ident_window: must be in [0.05, 1] s, '
                                 f'got {self.ident_window!r}')
            if not (is_finite_number(self.tone_min_amplitude) and self.tone_min_amplitude > 0):
                raise ValueError(f'{prefix}.tone_min_amplitude: must be > 0, '
                                 f'got {self.tone_min_amplitude!r}')
        else:
            for f in self.frequencies_hz:
                if not (is_finite_number(f) and f > 0):
                    raise ValueError(f'{prefix}.frequencies_hz: each must be > 0, got {f!r}')
        if not self.frequencies_hz and not self.include_dc:
            raise ValueError(f'{prefix}.frequencies_hz: empty and include_dc false: '
                             'nothing to estimate')
        if not isinstance(self.phasor, bool):
            raise ValueError(f'{prefix}.phasor: must be true or false, got {self.phasor!r}')
        for key in ('q', 'r'):
            v = getattr(self, key)
            if not (is_finite_number(v) and v > 0):
                raise ValueError(f'{prefix}.{key}: must be > 0, got {v!r}')
        if not (is_finite_number(self.zero_threshold) and self.zero_threshold >= 0):
            raise ValueError(f'{prefix}.zero_threshold: must be >= 0 A (0: off), '
                             f'got {self.zero_threshold!r}')
        if not (is_finite_number(self.isolation_window) and self.isolation_window > 0):
            raise ValueError(f'{prefix}.isolation_window: must be > 0 s, '
                             f'got {self.isolation_window!r}')
        if not (is_finite_number(self.arm_delay) and self.arm_delay >= 0):
            raise ValueError(f'{prefix}.arm_delay: must be >= 0 s, got {self.arm_delay!r}')
        if not (is_finite_number(self.gamma_r) and self.gamma_r >= 0):
            raise ValueError(f'{prefix}.gamma_r: must be >= 0 (0: off), got {self.gamma_r!r}')

    @property
    def auto(self) -> bool:
        """frequencies_hz: auto (identified online)."""
        return isinstance(self.frequencies_hz, str)


def exosystem(freqs_hz, include_dc: bool, Ts: float):
    """Discrete exosystem of eq. 8-9 and output row Theta of eq. 10-11: (Phi, Theta)."""
    blocks = []
    theta = []
    if include_dc:
        blocks.append(np.eye(1))
        theta.append(1.0)
    for f in freqs_hz:
        a = 2.0 * math.pi * f * Ts
        c, s = math.cos(a), math.sin(a)
        blocks.append(np.array([[c, s], [-s, c]]))
        theta.extend([1.0, 0.0])
    n = sum(b.shape[0] for b in blocks)
    Phi = np.zeros((n, n))
    i = 0
    for b in blocks:
        m = b.shape[0]
        Phi[i:i + m, i:i + m] = b
        i += m
    return Phi, np.array(theta)


def steady_state_gain(Phi, Theta, q: float, r: float, iters: int = 20000, tol: float = 1e-13):
    """Steady-state Kalman gain of the exosystem observer (DARE by fixed-point iteration)."""
    n = Phi.shape[0]
    P = np.eye(n)
    Q = q * np.eye(n)
    H = Theta.reshape(1, n)
    for _ in range(iters):
        S = float((H @ P @ H.T)[0, 0]) + r
        K = (P @ H.T) / S
        Pu = P - K @ H @ P
        Pn = Phi @ Pu @ Phi.T + Q
        if np.abs(Pn - P).max() < tol * max(1.0, np.abs(P).max()):
            P = Pn
            break
        P = Pn
    S = float((H @ P @ H.T)[0, 0]) + r
    return (P @ H.T / S).ravel()


class HarmonicFaultEstimator:
    """Two channels (alpha, beta) of the exosystem observer; a-priori/a-posteriori form."""

    def __init__(self, params: FTCParams, Ts: float):
        self.Phi, self.Theta = exosystem(params.frequencies_hz, params.include_dc, Ts)
        self.L = steady_state_gain(self.Phi, self.Theta, params.q, params.r)
        n = self.Phi.shape[0]
        self.psi = np.zeros((2, n))      # a-priori state for the current sample, per channel
        # Precomputed so that one step is two small mat-vecs per channel.
        self._M = self.Phi - np.outer(self.Phi @ self.L, self.Theta)   # psi -> Phi (I - L Theta) psi
        self._PL = self.Phi @ self.L
        self._thl = float(self.Theta @ self.L)
        self._tmp = np.zeros(n)
        self._out = np.zeros(4)

    def reset(self) -> None:
        self.psi[:] = 0.0

    def step(self, z_alpha: float, z_beta: float):
        """Update with the fault measurement at t_k; returns (f_k|k alpha, beta, f_k+1|k alpha, beta)."""
        # prior = psi Theta, post = prior + (z - prior) Theta L, psi <- psi M^T + z (Phi L)^T,
        # next = psi Theta: compiled (ftc_kernel.harmonic_update), psi updated in place
        K.harmonic_update(self.psi, self._M, self._PL, self.Theta, self._thl, self.psi.shape[1],
                          z_alpha, z_beta, self._tmp, self._out)
        return tuple(self._out.tolist())


class PhasorFaultEstimator:
    """The paper's exosystem (eq. 7-11) shared by both channels: per tone psi = A (sin, cos)(w t
    + phi) with f_a = psi_1, f_b = psi_2 (a single negative-sequence phasor, 2 states instead of
    4), an offset per channel if include_dc; 2-dim measurement (z_a, z_b), steady-state Kalman
    gain. Same step() contract as HarmonicFaultEstimator."""

    def __init__(self, params: FTCParams, Ts: float, iters: int = 200000, tol: float = 1e-13):
        blocks = [np.eye(2)] if params.include_dc else []
        for f in params.frequencies_hz:
            a = 2.0 * math.pi * f * Ts
            c, s = math.cos(a), math.sin(a)
            blocks.append(np.array([[c, s], [-s, c]]))
        n = 2 * len(blocks)
        Phi = np.zeros((n, n))
        H = np.zeros((2, n))
        for i, b in enumerate(blocks):
            Phi[2 * i:2 * i + 2, 2 * i:2 * i + 2] = b
            H[:, 2 * i:2 * i + 2] = np.eye(2)
        P = np.eye(n)
        Q = params.q * np.eye(n)
        R = params.r * np.eye(2)
        for _ in range(iters):
            K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
            Pn = Phi @ (P - K @ H @ P) @ Phi.T + Q
            if np.abs(Pn - P).max() < tol * max(1.0, np.abs(P).max()):
                P = Pn
                break
            P = Pn
        self.L = np.ascontiguousarray(P @ H.T @ np.linalg.inv(H @ P @ H.T + R))
        self.Phi, self.H = Phi, H
        self.psi = np.zeros(n)           # a-priori state for the current sample
        self._post = np.zeros(n)
        self._out = np.zeros(4)

    def reset(self) -> None:
        self.psi[:] = 0.0

    def step(self, z_alpha: float, z_beta: float):
        """Update with the fault measurement at t_k; returns (f_k|k alpha, beta, f_k+1|k alpha, beta)."""
        # post_state = psi + L (z - H psi), post = H post_state, psi <- Phi post_state,
        # next = H psi: compiled (ftc_kernel.phasor_update), psi updated in place
        K.phasor_update(self.psi, self.L, self.Phi, self.H, z_alpha, z_beta, self._post,
                        self._out)
        return tuple(self._out.tolist())


ISO_PRE_SAMPLES = 100       # samples before detection kept for isolation (20 ms at 200 us)
ISO_PRE_ZERO = 0.3          # ... when |i_0| is above this fraction of zero_threshold
IDENT_MAX_WINDOW = 1.0      # s: the refinement uses at most the last second of residual
IDENT_F_MIN = 2.0           # Hz: below, the offset (DC) state holds it
IDENT_STATOR_GUARD = 3.0    # Hz: no tone taken within this of the stator frequency
IDENT_REL = 0.2             # a tone is at least this fraction of the strongest one
IDENT_RETUNE = 2e-3         # relative frequency change that rebuilds the estimator
IDENT_STATIONARY = 5e-3     # the two halves of a refinement record agree within this
IDENT_REFINE_PERIOD = 0.25  # s between refinements (each costs three FFTs of up to 1 s)


def identify_tones(z, Ts: float, max_tones: int, a_min: float, f_stator: float = None):
    """Tones of a complex residual record z = r_a + j r_b (not in the paper; issue 8).

    Spectral identification: Hann window, zero-padded FFT (x8) of the COMPLEX residual, so each
    sequence has its own line (eq. 7's fault, f_a + j f_b = j A e^{-j(w t + phi)}, sits at -f; a
    single-phase harmonic at both +f and -f), local maxima above max(a_min, IDENT_REL x the
    strongest) with IDENT_F_MIN <= |f| <= Nyquist / 4, none within IDENT_STATOR_GUARD of the
    signed stator frequency (there the residual holds the observer's own model error, the loop
    FTCParams.q warns about); each peak refined by parabolic interpolation of the log magnitude
    (Grandke, IEEE TIM 32(2) 1983: with a Hann window the bias is < 1 % of a bin); the two
    sequences of one |f| count once (the per-channel estimator models both). Keeping the
    sequences apart matters: the fault-induced speed ripple at f_s - f puts an observer
    model error of the opposite sequence at ~f (measured: combined, 13 Hz read as 12.73 Hz).
    Returns [(|frequency| Hz, amplitude A)] strongest first, at most max_tones.
    """
    z = np.asarray(z, complex)
    n = len(z)
    if n < 16:
        return []
    z = z - z.mean()
    w = np.hanning(n)
    nfft = 8 * (1 << (n - 1).bit_length())
    X = np.fft.fftshift(np.fft.fft(z * w, nfft))
    f = np.fft.fftshift(np.fft.fftfreq(nfft, Ts))
    P = np.abs(X) / w.sum()        # amplitude of a complex line A e^{j w t}
    keep = (np.abs(f) >= IDENT_F_MIN) & (np.abs(f) <= 0.125 / Ts)
    peaks = np.flatnonzero((P[1:-1] > P[:-2]) & (P[1:-1] >= P[2:])) + 1
    peaks = peaks[keep[peaks]]
    if f_stator is not None:
        peaks = peaks[np.abs(f[peaks] - f_stator) > IDENT_STATOR_GUARD]
    if not len(peaks):
        return []
    peaks = peaks[np.argsort(-P[peaks])]
    floor = max(a_min, IDENT_REL * P[peaks[0]])
    sep = 2.0 / (n * Ts)
    df = f[1] - f[0]
    out = []
    for j in peaks:
        if P[j] < floor or len(out) >= max_tones:
            break
        lm, l0, lp = np.log(P[j - 1:j + 2])
        d = 0.5 * (lm - lp) / (lm - 2.0 * l0 + lp)
        fj = abs(f[j] + d * df)
        if all(abs(fj - g) > sep for g, _ in out):
            out.append((float(fj), float(P[j])))
    return out


class AutoHarmonicEstimator:
    """``frequencies_hz: auto``: identify the fault tones online, then estimate them with the
    per-channel exosystem observer (HarmonicFaultEstimator's) on the identified frequencies.

    Not in the paper (issue 8: a real drive does not know the frequencies of a sensor fault).
    Choice, docs/ftc.md: spectral identification (identify_tones) on the residual recorded
    after detection, first after ident_window, then every IDENT_REFINE_PERIOD on the last
    IDENT_MAX_WINDOW seconds recorded since the last rebuild (frequency resolution and accuracy
    grow with the record), the estimator rebuilt when a frequency moves by more than
    IDENT_RETUNE, keeping the states of the tones it keeps (each tone's pair is its current
    sin/cos value, continuous across a small retune). Before the first identification only the
    offset state (include_dc) acts.

    The per-sample part (recording the residual, the estimator step) is compiled
    (ftc_kernel.ftc_step); the estimator's arrays are preallocated for max_tones, the record is
    a ring of IDENT_MAX_WINDOW seconds, and :meth:`identify` (numpy FFT) runs as the step's
    event (ftc_kernel.EV_IDENTIFY), rebuilding the arrays in place.
    """

    def __init__(self, params: FTCParams, Ts: float, fs, si):
        self.params = params
        self.Ts = Ts
        self.n_win = max(16, int(round(params.ident_window / Ts)))
        self.n_refine = max(self.n_win, int(round(IDENT_REFINE_PERIOD / Ts)))
        self.n_max = int(round(IDENT_MAX_WINDOW / Ts))
        self._dc = 1 if params.include_dc else 0
        n = self._dc + 2 * params.max_tones
        self.psi = np.zeros((2, n))      # the first si[SI_N_EST] states are in use
        self.M = np.zeros((n, n))
        self.PL = np.zeros(n)
        self.Theta = np.zeros(n)
        self.tmp = np.zeros(n)
        self._out = np.zeros(4)
        self.buf = np.zeros(self.n_max, complex)   # residual record (ring)
        self._fs, self._si = fs, si      # FaultTolerance's state arrays
        self.reset()

    def reset(self) -> None:
        self.freqs = ()
        self.amplitudes = ()
        self._load(self._build(()))
        si = self._si
        si[K.SI_COLLECTING] = si[K.SI_SINCE] = si[K.SI_BUF_POS] = si[K.SI_BUF_CNT] = 0
        si[K.SI_NFREQS] = si[K.SI_HAS_FSTATOR] = 0

    def _build(self, freqs):
        if not freqs and not self.params.include_dc:
            return None
        import dataclasses
        return HarmonicFaultEstimator(dataclasses.replace(self.params, frequencies_hz=freqs),
                                      self.Ts)

    def _load(self, est) -> None:
        """The estimator's matrices into the preallocated arrays (same objects), state zero."""
        self.psi[:] = 0.0
        self.M[:] = 0.0
        self.PL[:] = 0.0
        self.Theta[:] = 0.0
        n = 0 if est is None else est.psi.shape[1]
        if est is not None:
            self.M[:n, :n] = est._M
            self.PL[:n] = est._PL
            self.Theta[:n] = est.Theta
            self._fs[K.S_THL] = est._thl
        self._si[K.SI_N_EST] = n

    @property
    def collecting(self) -> bool:
        """Detection latched: the residual is being recorded."""
        return bool(self._si[K.SI_COLLECTING])

    @property
    def f_stator(self):
        """Stator frequency of the last step (Hz), None before the first period."""
        return float(self._fs[K.S_F_STATOR]) if self._si[K.SI_HAS_FSTATOR] else None

    def record(self):
        """The recorded residual z_alpha + j z_beta, oldest first (a new array)."""
        cnt, pos = self._si[K.SI_BUF_CNT], self._si[K.SI_BUF_POS]
        if cnt < self.n_max:
            return self.buf[:cnt].copy()
        return np.concatenate((self.buf[pos:], self.buf[:pos]))

    def _tones(self, z):
        return tuple(sorted(identify_tones(z, self.Ts, self.params.max_tones,
                                           self.params.tone_min_amplitude, self.f_stator)))

    def identify(self) -> None:
        """The event of ftc_kernel.EV_IDENTIFY: tones of the record, estimator rebuilt on them
        if they moved."""
        buf = self.record()
        tones = self._tones(buf)
        freqs = tuple(f for f, _ in tones)
        if self.freqs and len(buf) >= 2 * self.n_win:
            # refinement only on a stationary record: while the compensation converges it
            # changes the observer's own error at the tones (part of the residual), the record
            # is not one tone and its peak is pulled (EKF: 13 Hz read as 12.73 Hz at 1 s).
            # Both halves must give the same frequencies within IDENT_STATIONARY.
            h = len(buf) // 2
            a, b = self._tones(buf[:h].copy()), self._tones(buf[h:].copy())
            if len(a) != len(freqs) or len(b) != len(freqs) or any(
                    abs(x[0] - y[0]) > IDENT_STATIONARY * y[0] for x, y in zip(a, b)):
                return
        same = (len(freqs) == len(self.freqs) and all(
            abs(a - b) <= IDENT_RETUNE * b for a, b in zip(freqs, self.freqs)))
        self.amplitudes = tuple(a for _, a in tones)
        if same:
            return
        old_n, old_f = self._si[K.SI_N_EST], self.freqs
        old_psi = self.psi.copy()
        new = self._build(freqs)
        self._load(new)
        self.freqs = freqs
        self._si[K.SI_NFREQS] = len(freqs)
        self._fs[K.S_FREQ:K.S_FREQ + len(freqs)] = freqs
        if new is None:
            return
        n = self._si[K.SI_N_EST]
        if not old_f:
            # first tones: replay the record so the estimator starts where it would be had it
            # known the frequencies from the detection on (its time constant, ~0.3 s at
            # q = 1e-6, is of the order of the record)
            K.harmonic_replay(self.psi, self.M, self.PL, self.Theta, self._fs[K.S_THL], n,
                              buf, self.tmp, self._out)
        elif old_n > 0:
            dc = self._dc
            self.psi[:, :dc] = old_psi[:, :dc]
            for i, fn in enumerate(freqs):      # keep the state of a tone that stays
                for j, fo in enumerate(old_f):
                    if abs(fn - fo) <= 0.05 * fo:
                        self.psi[:, dc + 2 * i:dc + 2 * i + 2] = \
                            old_psi[:, dc + 2 * j:dc + 2 * j + 2]


class SensorFaultClass:
    """``fault_class: sensor`` (eq. 6-7, 41-42): the exosystem estimator reconstructs the
    fault from the residual r = y - i_model; once detected, its one-step prediction f_next
    corrects the next measurement before the observer uses it (ftc_kernel.ftc_step_b)."""

    name = 'sensor'
    mode = C.FTC_MODES.index('sensor_exosystem')
    kernel = K.CLASS_SENSOR


class DynamicsFaultClass:
    """``fault_class: dynamics`` (eq. 1 f_s, 43): the estimator's measurement is the one-step
    prediction error of the current from the previous MEASURED current (over Ts: A/s) plus the
    disturbance the plant model already used; once detected, its prediction d_next is
    compensated by u_ad = -d_next/g (eq. 43) and told to the observer (ftc_kernel.ftc_step_a/b)."""

    name = 'dynamics'
    mode = C.FTC_MODES.index('dynamics_compensation')
    kernel = K.CLASS_DYNAMICS


# the FTC's fault classes, registered once: ftc.fault_class names one, the FTC kernel does its
# reconstruction, /control/ftc's mode is its FTC_MODES entry
FAULT_CLASSES = {c.name: c for c in (SensorFaultClass, DynamicsFaultClass)}


def _pair(i):
    return property(lambda self: (float(self.fs[i]), float(self.fs[i + 1])))


class FaultTolerance:
    """Residual (eq. 39), latched detection, reconstruction (eq. 41-42) and reconfiguration (eq. 43).

    The residual compares the measured current with a *current model*: the stator-current
    equations of eq. 2 (rows 1-2), driven by the voltage actually applied and by the observer's
    rotor-flux and speed estimates, integrated exactly over each period (they are linear in i_s
    with the flux, speed and voltage held). Why not the observer's own current estimate: an
    observer that corrects its current with the measurement follows a slowly varying additive
    sensor fault, so its innovation only shows the fault's change over one sample; fed back
    as a measurement correction that innovation carries no information about the fault itself
    (the loop has a neutral fixed point and drifts - measured). The stator current dynamics are
    fast and stable (a1 ~ -97 1/s) and their parameters are the best known of the machine, so
    the model reproduces the true current within ~0.02 A in healthy operation.

    * residual and detection (both fault classes): the model runs open loop from its own
      previous value (never from the measurement), so y - i_model = sensor fault + model
      error, or, for a dynamics fault, the response of the current dynamics (pole a1 ~ -97 /s)
      to the uncompensated part of f_s (300 A/s at 15 Hz -> ~2 A). Earlier the dynamics class
      detected on the one-step prediction error, which is only Ts*f_s = 0.06 A (below the
      0.3 A threshold): detection came by noise, 1.4-7 s late (measured);
    * sensor reconstruction: the estimator is driven by that open-loop residual;
    * dynamics reconstruction: a one-step prediction from the measured current of the previous
      sample with the disturbance d already compensated, so (y - i_pred)/Ts is what the model
      still misses of f_s.

    Stability of the measurement-correction loop (see FTCParams.q): the estimator's gain at
    the stator fundamental must be small, since there the residual carries the observer's own
    flux/speed error, not the fault.

    The per-sample computation is compiled (ftc_kernel: ftc_step, ftc_hold, ftc_values) on
    the arrays of ``kernel_args`` (created here once, updated in place); the attributes below
    read them.
    """

    def __init__(self, params: FTCParams, Ts: float, coeffs):
        params.validate()
        self.params = params
        self.Ts = Ts
        self.c = coeffs
        self.g = coeffs.g
        self.fault_class = FAULT_CLASSES[params.fault_class]
        fc = np.zeros(K.F_LEN)
        fc[K.F_A1], fc[K.F_A2], fc[K.F_A3] = coeffs.a1, coeffs.a2, coeffs.a3
        fc[K.F_P], fc[K.F_G], fc[K.F_TS] = coeffs.p, coeffs.g, Ts
        fc[K.F_THRESHOLD], fc[K.F_ZTHR] = params.threshold, params.zero_threshold
        fc[K.F_GAMMA_R] = params.gamma_r
        fc[K.F_ISO_PRE_THR] = ISO_PRE_ZERO * params.zero_threshold
        fc[K.F_H] = 0.5 * 3.0 ** 0.5
        fc[K.F_HALF_ZTHR] = 0.5 * params.zero_threshold
        fc[K.F_TWO_PI_TS] = 2.0 * math.pi * Ts
        fc[K.F_TWO] = 2.0
        ic = np.zeros(K.FI_LEN, np.int64)
        ic[K.FI_N_CONFIRM] = params.n_confirm
        ic[K.FI_ISO_STEPS] = max(1, int(round(params.isolation_window / Ts)))
        ic[K.FI_ENABLED] = 1 if params.enabled else 0
        ic[K.FI_AUTO] = 1 if params.auto else 0
        ic[K.FI_KIND] = K.KIND_PHASOR if (params.phasor and not params.auto) else K.KIND_HARMONIC
        ic[K.FI_CLASS] = self.fault_class.kernel
        ic[K.FI_CLASS_MODE] = self.fault_class.mode
        max_tones = params.max_tones if params.auto else 0
        self.fs = fs = np.zeros(K.S_FREQ + max(1, max_tones))
        self.si = si = np.zeros(K.SI_LEN, np.int64)
        harmonic = ph = None
        if params.auto:
            self.estimator = harmonic = AutoHarmonicEstimator(params, Ts, fs, si)
            ic[K.FI_N_WIN], ic[K.FI_N_REFINE] = harmonic.n_win, harmonic.n_refine
            ic[K.FI_N_MAX] = harmonic.n_max
            ic[K.FI_MAX_TONES] = params.max_tones
            h_arrays = (harmonic.psi, harmonic.M, harmonic.PL, harmonic.Theta, harmonic.tmp)
        elif params.phasor:
            self.estimator = ph = PhasorFaultEstimator(params, Ts)
        else:
            self.estimator = e = HarmonicFaultEstimator(params, Ts)
            h_arrays = (e.psi, e._M, e._PL, e.Theta, e._tmp)
        if ph is None:
            p_arrays = (np.zeros(1), np.zeros((1, 2)), np.zeros((1, 1)), np.zeros((2, 1)),
                        np.zeros(1))
        else:
            p_arrays = (ph.psi, ph.L, ph.Phi, ph.H, ph._post)
            h_arrays = (np.zeros((2, 1)), np.zeros((1, 1)), np.zeros(1), np.zeros(1),
                        np.zeros(1))
        buf = harmonic.buf if params.auto else np.zeros(1, complex)
        self._xs = np.zeros(5)           # x_hat handed to step/hold
        self._rec = np.zeros(16)         # values()
        self._pos = np.arange(16, dtype=np.int64)
        self.kernel_args = (fc, ic, fs, si, np.zeros((ISO_PRE_SAMPLES, 3)), buf, *h_arrays,
                            *p_arrays, np.zeros(4))
        self.reset()

    def reset(self) -> None:
        """Back to the state at construction (arrays kept: same objects)."""
        fc, _, fs, si = self.kernel_args[:4]
        fs[:] = 0.0
        si[:] = 0
        si[K.SI_ISO_N] = -1              # not isolating
        K.set_kappa(1.0, fc, fs)
        self.estimator.reset()
        if not self.params.auto:
            si[K.SI_N_EST] = self.estimator.psi.shape[-1]
            if not self.params.phasor:
                fs[K.S_THL] = self.estimator._thl

    # what the kernel keeps, read back (the /control/ftc record: values())
    residual = property(lambda self: float(self.fs[K.S_RESIDUAL]))
    detected = property(lambda self: bool(self.si[K.SI_DETECTED]))
    phase = property(lambda self: int(self.si[K.SI_PHASE]))     # isolated sensor: 0, 1-3 = a-c
    count = property(lambda self: int(self.si[K.SI_COUNT]))
    kappa = property(lambda self: float(self.fs[K.S_KAPPA]))
    Ad = property(lambda self: float(self.fs[K.S_AD]))
    Bd = property(lambda self: float(self.fs[K.S_BD]))
    f_hat = _pair(K.S_FH_A)            # sensor-fault estimate at t_k
    f_next = _pair(K.S_FN_A)           # predicted sensor fault at t_k+1 (measurement correction)
    d_next = _pair(K.S_DN_A)           # dynamics-fault estimate for [t_k, t_k+1] (A/s)
    u_ad = _pair(K.S_UAD_A)            # eq. 43 additional voltage for [t_k, t_k+1]

    @property
    def i_model(self):
        """The open-loop current model at t_k (A)."""
        return float(self.fs[K.S_IM_A]), float(self.fs[K.S_IM_B])

    @i_model.setter
    def i_model(self, v) -> None:
        self.fs[K.S_IM_A], self.fs[K.S_IM_B] = v

    def step(self, y_a: float, y_b: float, x_hat, armed: bool = True, y_0: float = 0.0):
        """Advance one sample with the raw measured current y at t_k and the estimate at t_k.

        The flux rotates by p*omega*Ts per period (0.056 rad at 140 rad/s, Ts = 200 us): holding
        the estimate of t_k-1 over the period would bias the model by ~0.3 A, so the back-EMF is
        averaged over the two ends of the period (trapezoid, second order); the voltage is
        exactly held (ZOH, as the inverter applies it). Compiled: ftc_kernel.ftc_step.
        """
        xs = self._xs
        xs[0], xs[1], xs[2], xs[3], xs[4] = x_hat[0], x_hat[1], x_hat[2], x_hat[3], x_hat[4]
        a = self.kernel_args
        armed = bool(armed)
        code = K.ftc_step(y_a, y_b, y_0, xs, armed, *a)
        while code:
            self.event(code)
            code = K.ftc_step(y_a, y_b, y_0, xs, armed, *a)
        return self

    def event(self, code: int) -> None:
        """The Python work a kernel step asked for (ftc_kernel.EV_*), before it resumes."""
        if code == K.EV_IDENTIFY:
            self.estimator.identify()
        else:
            raise ValueError(f'FaultTolerance.event: unknown event code {code}')

    @property
    def mode(self) -> int:
        """/control/ftc mode (contract.FTC_MODES): 0 monitoring (nothing detected or FTC
        disabled), 1 sensor-fault exosystem correction, 2 dynamics compensation (eq. 43),
        3 two-sensor operation (a phase sensor isolated)."""
        return int(self.values()[10])

    def values(self):
        """The /control/ftc record (ftc_kernel.ftc_values), in contract.FTC.fields order as
        DriveController.ftc_values documents it."""
        fc, ic, fs, si = self.kernel_args[:4]
        K.ftc_values(self._rec, self._pos, 0, fc, ic, fs, si)
        return tuple(self._rec.tolist())

    def identified_hz(self, n: int):
        """The first n identified fault frequencies (auto mode), zero-padded."""
        f = tuple(self.estimator.freqs) if self.params.auto else ()
        return (f + (0.0,) * n)[:n]

    def hold(self, x_hat, u_a: float, u_b: float) -> None:
        """Remember what acts over [t_k, t_k+1]: the voltage applied (eq. 43 part included),
        the disturbance the model assumes (d_next, dynamics mode) and the estimate at t_k."""
        xs = self._xs
        xs[0], xs[1], xs[2], xs[3], xs[4] = x_hat[0], x_hat[1], x_hat[2], x_hat[3], x_hat[4]
        fc, _, fs, si = self.kernel_args[:4]
        K.ftc_hold(xs, u_a, u_b, fc, fs, si)
