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
  DC state catches offsets), f = Theta psi (eq. 10-11), and a steady-state Kalman gain. It is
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

FAULT_CLASSES = ('sensor', 'dynamics')


@dataclass(frozen=True)
class FTCParams:
    """FTC configuration (scenario section ``ftc``)."""

    enabled: bool = True
    fault_class: str = 'sensor'         # which fault class the reconstruction is designed for
    threshold: float = 0.3              # A, on the eq. 39 residual
    n_confirm: int = 5                  # consecutive samples above threshold before latching
    frequencies_hz: tuple = (20.0,)     # known fault frequencies (eq. 9)
    include_dc: bool = True             # estimate an offset too
    q: float = 1.0e-3                   # exosystem process noise (per state, per step)
    r: float = 1.0                      # fault-measurement noise (relative)

    def validate(self, prefix: str = 'ftc') -> None:
        if self.fault_class not in FAULT_CLASSES:
            raise ValueError(f'{prefix}.fault_class: expected one of {FAULT_CLASSES}, '
                             f'got {self.fault_class!r}')
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f'{prefix}.threshold: must be > 0, got {self.threshold!r}')
        if not (isinstance(self.n_confirm, int) and self.n_confirm >= 1):
            raise ValueError(f'{prefix}.n_confirm: must be an integer >= 1')
        for f in self.frequencies_hz:
            if not (isinstance(f, (int, float)) and math.isfinite(f) and f > 0):
                raise ValueError(f'{prefix}.frequencies_hz: each must be > 0, got {f!r}')
        if not self.frequencies_hz and not self.include_dc:
            raise ValueError(f'{prefix}.frequencies_hz: empty and include_dc false: '
                             'nothing to estimate')
        for key in ('q', 'r'):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{prefix}.{key}: must be > 0, got {v!r}')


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
        S = float(H @ P @ H.T) + r
        K = (P @ H.T) / S
        Pu = P - K @ H @ P
        Pn = Phi @ Pu @ Phi.T + Q
        if np.max(np.abs(Pn - P)) < tol * max(1.0, np.max(np.abs(P))):
            P = Pn
            break
        P = Pn
    S = float(H @ P @ H.T) + r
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

    def reset(self) -> None:
        self.psi[:] = 0.0

    def step(self, z_alpha: float, z_beta: float):
        """Update with the fault measurement at t_k; returns (f_k|k alpha, beta, f_k+1|k alpha, beta)."""
        z = np.array([z_alpha, z_beta])
        prior = self.psi @ self.Theta
        post = prior + (z - prior) * float(self.Theta @ self.L)
        self.psi = self.psi @ self._M.T + np.outer(z, self._PL)
        nxt = self.psi @ self.Theta
        return float(post[0]), float(post[1]), float(nxt[0]), float(nxt[1])


class FaultTolerance:
    """Residual (eq. 39), latched detection, reconstruction (eq. 41-42) and reconfiguration (eq. 43).

    One step per sample, after the observer: ``step(y, i_pred, g)`` returns the correction for the
    next sample. ``g = 1/(sigma Ls)`` is the input gain of the current dynamics (eq. 5).
    """

    def __init__(self, params: FTCParams, Ts: float, g: float):
        params.validate()
        self.params = params
        self.Ts = Ts
        self.g = g
        self.estimator = HarmonicFaultEstimator(params, Ts)
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        self.count = 0
        self.detected = False
        self.residual = 0.0
        self.f_hat = (0.0, 0.0)      # sensor-fault estimate at t_k
        self.f_next = (0.0, 0.0)     # predicted sensor fault at t_k+1 (measurement correction)
        self.d_next = (0.0, 0.0)     # dynamics-fault estimate for [t_k, t_k+1] (A/s)
        self.u_ad = (0.0, 0.0)       # eq. 43 additional voltage for [t_k, t_k+1]

    def step(self, y_a: float, y_b: float, ip_a: float, ip_b: float):
        """Advance one sample. y: raw measured current at t_k; ip: observer's a-priori prediction."""
        r_a = y_a - ip_a
        r_b = y_b - ip_b
        self.residual = abs(r_a) + abs(r_b)                      # eq. 39
        if not self.detected:
            self.count = self.count + 1 if self.residual > self.params.threshold else 0
            self.detected = self.count >= self.params.n_confirm
        active = self.params.enabled and self.detected
        if self.params.fault_class == 'sensor':
            fa, fb, na, nb = self.estimator.step(r_a, r_b)
            self.f_hat = (fa, fb)
            self.f_next = (na, nb) if active else (0.0, 0.0)
        else:
            d_a, d_b = self.d_next                               # what the observer used
            fa, fb, na, nb = self.estimator.step(d_a + r_a / self.Ts, d_b + r_b / self.Ts)
            self.f_hat = (fa, fb)
            if active:
                self.d_next = (na, nb)
                self.u_ad = (-na / self.g, -nb / self.g)         # eq. 43
            else:
                self.d_next = (0.0, 0.0)
                self.u_ad = (0.0, 0.0)
        return self
