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

import collections
import math
from dataclasses import dataclass

import numpy as np

from imftc_common import contract as C
from imftc_common.checks import is_finite_number
from . import ftc_kernel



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
        if np.max(np.abs(Pn - P)) < tol * max(1.0, np.max(np.abs(P))):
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
        self._out = np.zeros(4)

    def reset(self) -> None:
        self.psi[:] = 0.0

    def step(self, z_alpha: float, z_beta: float):
        """Update with the fault measurement at t_k; returns (f_k|k alpha, beta, f_k+1|k alpha, beta)."""
        # prior = psi Theta, post = prior + (z - prior) Theta L, psi <- psi M^T + z (Phi L)^T,
        # next = psi Theta: compiled (ftc_kernel.harmonic_step), psi updated in place
        ftc_kernel.harmonic_step(self.psi, self._M, self._PL, self.Theta, self._thl,
                                 z_alpha, z_beta, self._out)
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
            if np.max(np.abs(Pn - P)) < tol * max(1.0, np.max(np.abs(P))):
                P = Pn
                break
            P = Pn
        self.L = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        self.Phi, self.H = Phi, H
        self.psi = np.zeros(n)           # a-priori state for the current sample
        self._out = np.zeros(4)

    def reset(self) -> None:
        self.psi[:] = 0.0

    def step(self, z_alpha: float, z_beta: float):
        """Update with the fault measurement at t_k; returns (f_k|k alpha, beta, f_k+1|k alpha, beta)."""
        # post_state = psi + L (z - H psi), post = H post_state, psi <- Phi post_state,
        # next = H psi: compiled (ftc_kernel.phasor_step), psi updated in place
        ftc_kernel.phasor_step(self.psi, self.L, self.Phi, self.H, z_alpha, z_beta, self._out)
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
    per-channel exosystem observer (HarmonicFaultEstimator) on the identified frequencies.

    Not in the paper (issue 8: a real drive does not know the frequencies of a sensor fault).
    Choice, docs/ftc.md: spectral identification (identify_tones) on the residual recorded
    after detection, first after ident_window, then every IDENT_REFINE_PERIOD on the last
    IDENT_MAX_WINDOW seconds recorded since the last rebuild (frequency resolution and accuracy
    grow with the record), the estimator rebuilt when a frequency moves by more than
    IDENT_RETUNE, keeping the states of
    the tones it keeps (each tone's pair is its current sin/cos value, continuous across a small
    retune). Before the first identification only the offset state (include_dc) acts.
    Same step() contract as HarmonicFaultEstimator.
    """

    def __init__(self, params: FTCParams, Ts: float):
        self.params = params
        self.Ts = Ts
        self.n_win = max(16, int(round(params.ident_window / Ts)))
        self.n_refine = max(self.n_win, int(round(IDENT_REFINE_PERIOD / Ts)))
        self.n_max = int(round(IDENT_MAX_WINDOW / Ts))
        self.reset()

    def reset(self) -> None:
        self.freqs = ()
        self.amplitudes = ()
        self.inner = self._build(())
        self.collecting = False
        self._buf = []
        self._since = 0
        self.f_stator = None

    def _build(self, freqs):
        if not freqs and not self.params.include_dc:
            return None
        import dataclasses
        return HarmonicFaultEstimator(dataclasses.replace(self.params, frequencies_hz=freqs),
                                      self.Ts)

    def start(self) -> None:
        """Detection latched: record the residual from now on."""
        self.collecting = True
        self._buf = []
        self._since = 0

    def _tones(self, z):
        return tuple(sorted(identify_tones(z, self.Ts, self.params.max_tones,
                                           self.params.tone_min_amplitude, self.f_stator)))

    def _identify(self) -> None:
        tones = self._tones(self._buf)
        freqs = tuple(f for f, _ in tones)
        if self.freqs and len(self._buf) >= 2 * self.n_win:
            # refinement only on a stationary record: while the compensation converges it
            # changes the observer's own error at the tones (part of the residual), the record
            # is not one tone and its peak is pulled (EKF: 13 Hz read as 12.73 Hz at 1 s).
            # Both halves must give the same frequencies within IDENT_STATIONARY.
            h = len(self._buf) // 2
            a, b = self._tones(self._buf[:h]), self._tones(self._buf[h:])
            if len(a) != len(freqs) or len(b) != len(freqs) or any(
                    abs(x[0] - y[0]) > IDENT_STATIONARY * y[0] for x, y in zip(a, b)):
                return
        same = (len(freqs) == len(self.freqs) and all(
            abs(a - b) <= IDENT_RETUNE * b for a, b in zip(freqs, self.freqs)))
        self.amplitudes = tuple(a for _, a in tones)
        if same:
            return
        old, old_f = self.inner, self.freqs
        self.inner = self._build(freqs)
        self.freqs = freqs
        if not old_f and self.inner is not None:
            # first tones: replay the record so the estimator starts where it would be had it
            # known the frequencies from the detection on (its time constant, ~0.3 s at
            # q = 1e-6, is of the order of the record)
            for z in self._buf:
                self.inner.step(z.real, z.imag)
        elif old is not None and self.inner is not None:
            dc = 1 if self.params.include_dc else 0
            self.inner.psi[:, :dc] = old.psi[:, :dc]
            for i, fn in enumerate(freqs):      # keep the state of a tone that stays
                for j, fo in enumerate(old_f):
                    if abs(fn - fo) <= 0.05 * fo:
                        self.inner.psi[:, dc + 2 * i:dc + 2 * i + 2] = \
                            old.psi[:, dc + 2 * j:dc + 2 * j + 2]

    def step(self, z_alpha: float, z_beta: float):
        if self.collecting:
            self._buf.append(complex(z_alpha, z_beta))
            if len(self._buf) > self.n_max:
                del self._buf[0]
            self._since += 1
            if self._since >= (self.n_refine if self.freqs else self.n_win):
                self._since = 0
                self._identify()
        if self.inner is None:
            return 0.0, 0.0, 0.0, 0.0
        return self.inner.step(z_alpha, z_beta)


class SensorFaultClass:
    """``fault_class: sensor`` (eq. 6-7, 41-42): the exosystem estimator reconstructs the
    fault from the residual r = y - i_model; once detected, its one-step prediction f_next
    corrects the next measurement before the observer uses it."""

    name = 'sensor'
    mode = C.FTC_MODES.index('sensor_exosystem')

    @staticmethod
    def reconstruct(ftc, y_a, y_b, r_a, r_b, w_a, w_b, active) -> None:
        fa, fb, na, nb = ftc.estimator.step(r_a, r_b)
        ftc.f_hat = (fa, fb)
        ftc.f_next = (na, nb) if active else (0.0, 0.0)
        ftc._y_prev = (y_a - ftc.f_next[0], y_b - ftc.f_next[1])


class DynamicsFaultClass:
    """``fault_class: dynamics`` (eq. 1 f_s, 43): the estimator's measurement is the one-step
    prediction error of the current from the previous MEASURED current (over Ts: A/s) plus the
    disturbance the plant model already used; once detected, its prediction d_next is
    compensated by u_ad = -d_next/g (eq. 43) and told to the observer."""

    name = 'dynamics'
    mode = C.FTC_MODES.index('dynamics_compensation')

    @staticmethod
    def reconstruct(ftc, y_a, y_b, r_a, r_b, w_a, w_b, active) -> None:
        Ad, Bd = ftc.Ad, ftc.Bd
        p_a = y_a - (Ad * ftc._y_prev[0] + Bd * w_a)
        p_b = y_b - (Ad * ftc._y_prev[1] + Bd * w_b)
        d_a, d_b = ftc.d_next                                # what the plant model used
        fa, fb, na, nb = ftc.estimator.step(d_a + p_a / ftc.Ts, d_b + p_b / ftc.Ts)
        ftc.f_hat = (fa, fb)
        if active:
            ftc.d_next = (na, nb)
            ftc.u_ad = (-na / ftc.g, -nb / ftc.g)            # eq. 43
        else:
            ftc.d_next = (0.0, 0.0)
            ftc.u_ad = (0.0, 0.0)
        ftc._y_prev = (y_a, y_b)


# the FTC's fault classes, registered once: ftc.fault_class names one, FaultTolerance.step
# hands the reconstruction to it, /control/ftc's mode is its FTC_MODES entry
FAULT_CLASSES = {c.name: c for c in (SensorFaultClass, DynamicsFaultClass)}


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
    """

    def __init__(self, params: FTCParams, Ts: float, coeffs):
        params.validate()
        self.params = params
        self.Ts = Ts
        self.c = coeffs
        self.g = coeffs.g
        self._set_kappa(1.0)
        self.fault_class = FAULT_CLASSES[params.fault_class]
        if params.auto:
            self.estimator = AutoHarmonicEstimator(params, Ts)
        elif params.phasor:
            self.estimator = PhasorFaultEstimator(params, Ts)
        else:
            self.estimator = HarmonicFaultEstimator(params, Ts)
        self.reset()

    def _set_kappa(self, kappa: float) -> None:
        """Model resistances Rs, Rr = kappa x nominal: a1, a2 scale with kappa; exact ZOH
        discretisation of di/dt = a1 i + w (w held): i+ = Ad i + Bd w."""
        a1 = self.c.a1 * kappa
        self.kappa = kappa
        self._a2 = self.c.a2 * kappa
        self.Ad = math.exp(a1 * self.Ts)
        self.Bd = (self.Ad - 1.0) / a1

    def reset(self) -> None:
        self.estimator.reset()
        self.phase = 0
        self._iso_n = -1             # samples into the isolation window (-1: not isolating)
        self._iso_score = [0.0, 0.0, 0.0]
        self._iso_zero = 0.0
        self._iso_pre = collections.deque(maxlen=ISO_PRE_SAMPLES)
        self.count0 = 0
        self._set_kappa(1.0)
        self._sens = (0.0, 0.0)      # d i_model / d kappa (A per unit kappa)
        self.count = 0
        self.detected = False
        self.residual = 0.0
        self.i_model = (0.0, 0.0)
        self._w = (0.0, 0.0)         # voltage + disturbance forcing over the period (A/s)
        self._x_prev = None          # estimate at the start of the period
        self._y_prev = (0.0, 0.0)
        self.f_hat = (0.0, 0.0)      # sensor-fault estimate at t_k
        self.f_next = (0.0, 0.0)     # predicted sensor fault at t_k+1 (measurement correction)
        self.d_next = (0.0, 0.0)     # dynamics-fault estimate for [t_k, t_k+1] (A/s)
        self.u_ad = (0.0, 0.0)       # eq. 43 additional voltage for [t_k, t_k+1]

    def _emf(self, x):
        """Flux/speed part of eq. 2 rows 1-2: a2 phi_r + a3 p omega J phi_r (A/s)."""
        c = self.c
        w_e = c.p * x[4]
        a2 = self._a2
        return (a2 * x[2] + c.a3 * w_e * x[3], a2 * x[3] - c.a3 * w_e * x[2])

    def step(self, y_a: float, y_b: float, x_hat, armed: bool = True, y_0: float = 0.0):
        """Advance one sample with the raw measured current y at t_k and the estimate at t_k.

        The flux rotates by p*omega*Ts per period (0.056 rad at 140 rad/s, Ts = 200 us): holding
        the estimate of t_k-1 over the period would bias the model by ~0.3 A, so the back-EMF is
        averaged over the two ends of the period (trapezoid, second order); the voltage is
        exactly held (ZOH, as the inverter applies it).
        """
        Ad, Bd = self.Ad, self.Bd
        e1 = self._emf(x_hat)
        e0 = self._emf(self._x_prev) if self._x_prev is not None else e1
        w_a = self._w[0] + 0.5 * (e0[0] + e1[0])
        w_b = self._w[1] + 0.5 * (e0[1] + e1[1])
        # open-loop model (both fault classes): residual and detection, eq. 39
        m_a = Ad * self.i_model[0] + Bd * w_a
        m_b = Ad * self.i_model[1] + Bd * w_b
        self.i_model = (m_a, m_b)
        r_a = y_a - m_a
        r_b = y_b - m_b
        self.residual = abs(r_a) + abs(r_b)                      # eq. 39
        if self.params.gamma_r > 0 and not self.detected:
            self._adapt_kappa(r_a, r_b, x_hat)
        zthr = self.params.zero_threshold
        if not self.detected:
            self.count = self.count + 1 if (armed and self.residual > self.params.threshold) \
                else 0
            if zthr > 0:
                self.count0 = self.count0 + 1 if (armed and abs(y_0) > zthr) else 0
            self.detected = (self.count >= self.params.n_confirm
                             or self.count0 >= self.params.n_confirm)
            if self.detected and zthr > 0:
                self._iso_n = 0
            if self.detected and self.params.auto:
                self.estimator.start()
        if zthr > 0 and (self._iso_n >= 0 or not self.detected):
            self._isolate(y_a, y_b, y_0, m_a, m_b)
        if self.params.auto:
            self.estimator.f_stator = self._stator_frequency(x_hat)
        # while isolating and once a phase sensor is isolated the exosystem correction is off:
        # the observer stage rebuilds the current from the two healthy sensors instead
        active = self.params.enabled and self.detected and self._iso_n < 0 and not self.phase
        self.fault_class.reconstruct(self, y_a, y_b, r_a, r_b, w_a, w_b, active)
        return self

    def _isolate(self, y_a, y_b, y_0, m_a, m_b) -> None:
        """Which phase sensor (not in the paper; issue 8). Per phase x, d_x = sensor reading
        - model phase current (inverse Clarke of the current model; the readings are inverse
        Clarke of (y_a, y_b) + i_0). A fault on sensor x alone gives d_x = e_x = 3 i_0 and
        d_y = model error on the two others, so the score of hypothesis x,
        (d_x - 3 i_0)^2 + sum_{y != x} d_y^2, summed over isolation_window, is smallest for the
        faulty sensor: the zero sequence says THAT one sensor is wrong and by how much, the
        model residual says WHICH. If the mean |i_0| stays below zero_threshold / 2 the fault
        is common to the three sensors (the paper's alpha-beta fault): no phase, the
        exosystem path."""
        h = 0.5 * 3.0 ** 0.5
        r = (y_a - m_a, -0.5 * (y_a - m_a) + h * (y_b - m_b), -0.5 * (y_a - m_a) - h * (y_b - m_b))
        d = (r[0] + y_0, r[1] + y_0, r[2] + y_0)
        e = 3.0 * y_0
        sq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        s3 = [(d[x] - e) ** 2 + sq - d[x] * d[x] for x in range(3)]
        if self._iso_n < 0:
            # not detected yet: remember the recent samples that already carry a zero
            # sequence. The observer starts to explain the measured (faulty) current as soon
            # as the fault appears, and the current model it drives follows: the phase pattern
            # fades (fully absorbed, every d_x = i_0 and the hypotheses tie). A fault that
            # grows from zero (a harmonic, a stuck sensor) is detected late, so its earliest
            # samples are the informative ones.
            if abs(y_0) > ISO_PRE_ZERO * self.params.zero_threshold:
                self._iso_pre.append(s3)
            else:
                self._iso_pre.clear()
            return
        if self._iso_n == 0:
            for p in self._iso_pre:
                for x in range(3):
                    self._iso_score[x] += p[x]
        sc = self._iso_score
        for x in range(3):
            sc[x] += s3[x]
        self._iso_zero += abs(y_0)
        self._iso_n += 1
        if self._iso_n >= max(1, int(round(self.params.isolation_window / self.Ts))):
            if self._iso_zero / self._iso_n > 0.5 * self.params.zero_threshold:
                self.phase = 1 + min(range(3), key=sc.__getitem__)
            self._iso_n = -1

    @property
    def mode(self) -> int:
        """/control/ftc mode (contract.FTC_MODES): 0 monitoring (nothing detected or FTC
        disabled), 1 sensor-fault exosystem correction, 2 dynamics compensation (eq. 43),
        3 two-sensor operation (a phase sensor isolated)."""
        if not (self.detected and self.params.enabled):
            return 0
        if self.phase:     # isolated phase sensor: 0 none, 1-3 = a-c
            return 3
        return self.fault_class.mode

    def identified_hz(self, n: int):
        """The first n identified fault frequencies (auto mode), zero-padded."""
        f = tuple(self.estimator.freqs) if self.params.auto else ()
        return (f + (0.0,) * n)[:n]

    def _stator_frequency(self, x):
        """Electrical frequency of the estimated rotor flux (Hz), from its rotation over the
        period: the guard band of identify_tones."""
        x0 = self._x_prev
        if x0 is None:
            return None
        cross = x0[2] * x[3] - x0[3] * x[2]
        dot = x0[2] * x[2] + x0[3] * x[3]
        return math.atan2(cross, dot) / (2.0 * math.pi * self.Ts)

    def _adapt_kappa(self, r_a: float, r_b: float, x_hat) -> None:
        """Output-error gradient on the model's resistance factor (not in the paper; the
        sensitivity method of parameter estimation for fault detection, Isermann, Automatica
        20(4) 1984): s = d i_model/d kappa obeys s+ = Ad s + Bd (a1 i_model + a2 phi_hat)
        (nominal a1, a2: every resistance term scales with kappa), the residual is ~ dkappa s,
        and kappa += gamma_r Ts Re(r s)/(|s|^2 + s0^2), s0 = 0.1 A, removes dkappa at the rate
        gamma_r whatever the current level. Called before the detection latch, with the
        residual of this sample (r has not yet seen the new kappa)."""
        c = self.c
        m_a, m_b = self.i_model
        s_a, s_b = self._sens
        s_a = self.Ad * s_a + self.Bd * (c.a1 * m_a + c.a2 * x_hat[2])
        s_b = self.Ad * s_b + self.Bd * (c.a1 * m_b + c.a2 * x_hat[3])
        self._sens = (s_a, s_b)
        k = self.kappa + (self.params.gamma_r * self.Ts * (r_a * s_a + r_b * s_b)
                          / (s_a * s_a + s_b * s_b + 0.01))
        self._set_kappa(min(3.0, max(0.5, k)))

    def hold(self, x_hat, u_a: float, u_b: float) -> None:
        """Remember what acts over [t_k, t_k+1]: the voltage applied (eq. 43 part included),
        the disturbance the model assumes (d_next, dynamics mode) and the estimate at t_k."""
        g = self.c.g
        d_a, d_b = self.d_next
        self._w = (g * u_a + d_a, g * u_b + d_b)
        self._x_prev = x_hat
