"""Extended Kalman filter, paper section 4.2, eq. 35-38.

State X = [i_s_alpha, i_s_beta, phi_r_alpha, phi_r_beta, omega] (omega MECHANICAL rad/s) with
omega a random-walk state; measurement Y = the two stator currents, C = [I2 0] (eq. 35, 37);
Q (5 diag) and R (2 diag) from configuration; NOMINAL motor parameters.

Discrete model g (eq. 35) -- not spelled out in the paper
---------------------------------------------------------
Over [t_{k-1}, t_k] omega is constant (random walk), u and the known disturbance d (A/s, the
FTC's estimate of the eq. 1 fault) are held, so z = [i, phi] (complex, see :mod:`.base`)
obeys z' = A(omega) z + [g u + d, 0] with the complex 2x2 A = [[a1, -a3 beta], [a4, beta]],
beta = a5 + j p omega. g is the RK4-equivalent 4th-order Taylor map (same as the LO)::

    z_k = M z_{k-1} + Gamma (g u + d),   M = I + hA S,   Gamma = h S e1,
    S = I + hA/2 + h^2 A^2/6 + h^3 A^3/24                     (h = Ts)

evaluated in closed form with Cayley-Hamilton (A^2 = tau A - delta I, tau = a1 + beta,
delta = det A = beta (a1 + a3 a4)), so S = s0 I + s1 A and M = m0 I + m1 A with complex
scalars s0, s1, m0, m1. The Jacobian F (eq. 37) is the EXACT Jacobian of this discrete map:
the (i, phi) block is the real form of M (the map is complex-linear in z), the omega column is
dM/domega z + dGamma/domega (g u + d) by the chain rule through tau, delta, s0, s1, m0, m1
(checked against finite differences in the tests), and the omega row is [0 0 0 0 1].

Filter (eq. 36, standard order, consistent with the Observer.step contract)
---------------------------------------------------------------------------
predict (posterior k-1 -> prior k):   X- = g(X_{k-1}, u),   P- = F P F^T + Q
update with y_k:   nu = y_k - C X-,   S = C P- C^T + R (2x2, inverted in closed form),
                   K = P- C^T S^-1,   X = X- + K nu,   P = P- - K S K^T, then symmetrised.
The paper's eq. 36 writes the correction with Y(k) - C X(k) of the previous sample (a one-step
lag); here the innovation uses the prediction to t_k and the measurement at t_k.

Resistance factor (not in the paper, issue 8): with ``q_r > 0`` the state is augmented with
kappa (Rs, Rr = kappa x nominal, the thermal assumption of :func:`.base.resistance_step`), a
random walk: X = [i_s, phi_r, omega, kappa], F and P 6x6, F's kappa column the exact
derivative of the discrete map through a1, a4, a5 (all proportional to kappa). This is the
augmented (joint) EKF of induction-motor resistance identification (Atkinson, Acarnley &
Finch, IEEE TIA 27(6) 1991, rotor resistance; Barut, Bogosyan & Gokasan, IEEE TIE 54(1) 2007,
stator and rotor resistance with the speed); docs/ftc.md says why it replaced the dual law
here. kappa is a consider parameter (Schmidt-Kalman: zero gain, variance kept, cross-
covariances updated) while regenerating and after a detected fault (EKFParams.r_hold_regen).

Deviation from the paper: eq. 38 adds a PI speed-adaptation law on top of the EKF. With omega
a state of the filter, the Kalman gain already maps the current innovation onto omega (through
the cross-covariance P_{omega,i} built by the omega column of F); a second, PI-driven speed
estimate would double-count the same innovation and make the filter inconsistent with its own
covariance. It is therefore dropped.

``S`` (2x2 tuple) and ``nis`` (normalised innovation squared nu^T S^-1 nu, chi-square(2) under
a consistent filter) are exposed for consistency tests and for the FTC residual.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from imftc_common.checks import finite_number, is_finite_number, non_negative, positive
from . import ekf_kernel as K
from . import stage_kernel as SK
from .base import (P_REGEN, KernelObserver, check_resistance_params, check_state,
                   resistance_vector)
from .registry import ObserverType

__all__ = ['EKFParams', 'ExtendedKalmanFilter', 'ekf_model']


@dataclass(frozen=True)
class EKFParams:
    """EKF configuration (``observer.ekf.*``), all diagonal, per-sample (discrete) covariances.

    Values are per sample at the configured Ts (200 us for the defaults); rescale if Ts
    changes (q ~ Ts for a random walk).

    q: process noise [i_a, i_b (A^2), phi_a, phi_b (Wb^2), omega ((rad/s)^2)] per step.
       q_omega = 0.05 = (0.22 rad/s)^2 per step, i.e. a speed random walk whose one-step
       spread is of the order of the rated-torque acceleration (5 N.m / J = 1430 rad/s^2 ->
       0.29 rad/s per step): a 5 N.m load step gives a 2.1 rad/s transient error, 0.03 A
       current noise ~0.3 rad/s rms speed noise (q_omega = 0.01: 3.2 rad/s, 0.16 rad/s).
       q_i = 1e-5 A^2 (3 mA per step) is the one-step current-model error of the paper's
       +50 % Rs/Rr change (~20 A/s * Ts = 4 mA); q_phi = 1e-8 Wb^2 (flux-model drift).
    r: measurement noise variance of i_a, i_b (A^2); set to sigma^2 of the current sensor
       (default (0.032 A)^2). With sigma^2 << q_i the filter is conservative (NIS < 2).
    p0: initial covariance diagonal (cold start: current 1 A, flux 1 Wb, speed 32 rad/s std).
    p_reset: covariance diagonal installed by reset() (bumpless swap from another observer's
       converged estimate, believed to ~1 rad/s / 3 mWb): with p0 instead, a fresh EKF
       reset to a good estimate jumps by ~5 rad/s in its first steps; with p_reset ~0.16.
    gamma_r, r_factor_min, r_factor_max: resistance-factor adaptation, as the LO's
       (LOParams; base.resistance_step), driven by the EKF's innovation and run beside the
       filter (dual estimation: kappa is not a state, so F, P stay 5x5 and the paper's filter
       is unchanged when gamma_r = 0). r_factor_min/max also clamp the joint kappa (q_r).
    q_r: > 0 makes kappa (Rs, Rr = kappa x nominal) a sixth state of the filter, a random walk
       with this per-step variance (joint estimation, the augmented EKF of resistance
       identification; docs/ftc.md); F, P are then 6x6 and gamma_r must be 0. Why not the
       dual law: beside the filter its gradient sees only the part of the current error the
       flux and speed states leave (Rs = Rr x 0.7, reversal: kappa stopped at 0.88-0.92), and
       at speed it moved kappa away from the plant's; the joint filter's gain weighs the
       kappa, speed and flux directions with their cross-covariances. Default 0 (off, the
       paper's filter); paper.yaml and the issue 8 scenarios use 1e-9 per step (Ts = 200 us:
       5e-6 per second, kappa std 0.1 after ~30 min without information, the order of a
       winding's thermal time constant). Measured (mismatch x0.7 / x2, reversal and
       5 rad/s hold, seed 1): 1e-10, 1e-9, 1e-8 give the same true-flux error within 0.05
       points (0.09-0.28 %); the figure is not sensitive to it.
    p0_r, p_reset_r: kappa's initial variance (cold start; std 0.3, the issue's -30 % ..
       +100 % range) and the one installed by reset(): the same, because a swapped-in
       estimate carries no kappa (the filter keeps its own, possibly stale, value). Measured
       (open loop, plant x1.6 / x0.7, reset to the true state): with 0.09 kappa is within 1 %
       in 0.1 s and the speed error peaks at 0.7 rad/s; with 1e-4 kappa is still 23 % / 27 %
       off after 2 s and the speed error peaks at 1.7 / 1.5 rad/s.
    r_hold_regen: with q_r > 0, kappa is a consider parameter (Schmidt: no gain, variance
       kept, cross-covariances updated) while the estimated mechanical power is below
       -base.P_REGEN (regenerating: Kubota's unstable region, base.resistance_step); it
       always is while ``hold_resistance`` is set (after a detected fault). Measured: the
       joint filter does not need it on the issue 8 cases (reversal x0.7: 0.16 % true-flux
       error without, 0.12 % with); kept on, as the physics says kappa is weakly observable
       there.
    phi_min: below this a-priori flux modulus (Wb) the speed is not corrected (0: always).
       At zero flux the current equation does not depend on the speed (its only speed term
       is p omega J phi_r), so during the flux build-up any model error (a resistance
       mismatch) is read as speed: Rs = Rr x 0.7 gave a 63 rad/s spike at standstill. The
       speed row of P C^T is dropped from the update there and the speed's cross-covariances
       are cleared (omega and its variance are left to the prediction, the rest of the filter
       is unchanged): kept, the cross terms built up over the build-up made the speed jump by
       ~60 rad/s the moment the flux crossed phi_min.
    """

    q: Tuple[float, ...] = (1.0e-5, 1.0e-5, 1.0e-8, 1.0e-8, 5.0e-2)
    r: Tuple[float, ...] = (1.0e-3, 1.0e-3)
    p0: Tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0e3)
    p_reset: Tuple[float, ...] = (1.0e-3, 1.0e-3, 1.0e-5, 1.0e-5, 1.0)
    gamma_r: float = 0.0
    r_factor_min: float = 0.5
    r_factor_max: float = 3.0
    phi_min: float = 0.0
    q_r: float = 0.0
    p0_r: float = 0.09
    p_reset_r: float = 0.09
    r_hold_regen: bool = True

    def validate(self, prefix: str = 'observer.ekf') -> None:
        """Raise ValueError('observer.ekf.<key>: reason')."""
        for key, n, strict in (('q', 5, False), ('r', 2, True), ('p0', 5, True),
                               ('p_reset', 5, True)):
            v = getattr(self, key)
            if isinstance(v, (str, bytes)) or not hasattr(v, '__len__') or len(v) != n:
                raise ValueError(f'{prefix}.{key}: must be a sequence of {n} numbers '
                                 f'(diagonal), got {v!r}')
            for j, e in enumerate(v):
                finite_number(e, f'{prefix}.{key}', what=f'element {j} ')
                if strict and e <= 0:
                    raise ValueError(f'{prefix}.{key}: element {j} must be > 0, got {e!r}')
                if not strict and e < 0:
                    raise ValueError(f'{prefix}.{key}: element {j} must be >= 0, got {e!r}')
        check_resistance_params(self, prefix)
        if not is_finite_number(self.phi_min) or self.phi_min < 0:
            raise ValueError(f'{prefix}.phi_min: must be a number >= 0 (0: off), '
                             f'got {self.phi_min!r}')
        finite_number(self.q_r, f'{prefix}.q_r', '>= 0 (0: off)', non_negative)
        finite_number(self.p0_r, f'{prefix}.p0_r', '> 0', positive)
        finite_number(self.p_reset_r, f'{prefix}.p_reset_r', '> 0', positive)
        if not isinstance(self.r_hold_regen, bool):
            raise ValueError(f'{prefix}.r_hold_regen: must be true or false, '
                             f'got {self.r_hold_regen!r}')
        if self.q_r > 0 and self.gamma_r > 0:
            raise ValueError(f'{prefix}.q_r: joint kappa estimation (q_r > 0) excludes the '
                             f'dual law (gamma_r = {self.gamma_r!r}); set one of them to 0')


def ekf_model(c, Ts: float, x: Sequence[float], u_a: float, u_b: float,
              d_a: float = 0.0, d_b: float = 0.0, jacobian: bool = True):
    """Discrete model g of eq. 35 (RK4-equivalent, omega held) and its omega sensitivity.

    Returns ``(x_next[5], M, dz)`` with ``M = (M11, M12, M21, M22)`` the complex 2x2 block
    (d z_next / d z) and ``dz = (d i_next/d omega, d phi_next/d omega)`` (complex), or
    ``(x_next, None, None)`` if ``jacobian`` is False. Not in the paper (discretisation).
    The filter runs the same expressions, in the same order, compiled
    (:func:`.ekf_kernel.ekf_step`; tests/unit/test_ekf_kernel.py holds them bitwise equal).
    """
    h = Ts
    hh6 = h * h / 6.0             # S's Taylor weights h^2/6, h^3/24
    hhh24 = h * h * h / 24.0
    a1 = c.a1
    a3 = c.a3
    a4 = c.a4
    kap = c.a1 + c.a3 * c.a4
    jp = complex(0.0, c.p)
    i0 = complex(x[0], x[1])
    p0 = complex(x[2], x[3])
    w = x[4]
    bi = complex(c.g * u_a + d_a, c.g * u_b + d_b)
    beta = complex(c.a5, c.p * w)
    tau = a1 + beta
    delta = beta * kap
    s0 = 1.0 - hh6 * delta - hhh24 * tau * delta
    s1 = 0.5 * h + hh6 * tau + hhh24 * (tau * tau - delta)
    m0 = 1.0 - h * s1 * delta
    m1 = h * (s0 + s1 * tau)
    M11 = m0 + m1 * a1
    M12 = -a3 * (m1 * beta)
    M21 = a4 * m1
    M22 = m0 + m1 * beta
    Gi = h * (s0 + s1 * a1)
    Gp = h * s1 * a4
    i1 = M11 * i0 + M12 * p0 + Gi * bi
    p1 = M21 * i0 + M22 * p0 + Gp * bi
    xn = [i1.real, i1.imag, p1.real, p1.imag, w]
    if not jacobian:
        return xn, None, None
    ddel = jp * kap
    ds0 = -hh6 * ddel - hhh24 * (jp * delta + tau * ddel)
    ds1 = hh6 * jp + hhh24 * (2.0 * tau * jp - ddel)
    dm0 = -h * (ds1 * delta + s1 * ddel)
    dm1 = h * (ds0 + ds1 * tau + s1 * jp)
    di = ((dm0 + dm1 * a1) * i0 - a3 * (dm1 * beta + m1 * jp) * p0
          + h * (ds0 + ds1 * a1) * bi)
    dp = a4 * dm1 * i0 + (dm0 + dm1 * beta + m1 * jp) * p0 + h * ds1 * a4 * bi
    return xn, (M11, M12, M21, M22), (di, dp)


class ExtendedKalmanFilter(KernelObserver):
    """EKF on [i_s, phi_r, omega] with current measurements (paper eq. 35-37; eq. 38 dropped)."""

    name = 'ekf'

    def __init__(self, motor, Ts: float, params: Optional[EKFParams] = None,
                 x0: Optional[Sequence[float]] = None):
        c = self._setup(motor, Ts, params, EKFParams)
        p = self.params
        self._joint = p.q_r > 0           # kappa = x[5] (EKFParams.q_r)
        n = 6 if self._joint else 5
        self._Q = np.diag(np.asarray(tuple(p.q) + ((p.q_r,) if self._joint else ()),
                                     dtype=float))
        self._r1 = float(p.r[0])
        self._r2 = float(p.r[1])
        self._F = np.eye(n)               # rows 0-3 written by the kernel, rows 4.. identity
        self._T = np.empty((n, n))
        self._out = np.zeros(K.OUT_LEN)
        self._x = np.zeros(n)             # the kernel's posterior; x_hat is its list copy
        if self._joint:
            self._x[5] = 1.0
        h = self.Ts
        kc = np.zeros(K.CONST_LEN)
        kc[K.C_H] = h
        kc[K.C_HH6] = h * h / 6.0
        kc[K.C_HHH24] = h * h * h / 24.0
        kc[K.C_A1] = c.a1
        kc[K.C_A3] = c.a3
        kc[K.C_A4] = c.a4
        kc[K.C_A5] = c.a5
        kc[K.C_G] = c.g
        kc[K.C_P] = float(c.p)
        kc[K.C_R1] = self._r1
        kc[K.C_R2] = self._r2
        kc[K.C_PHIMIN2] = p.phi_min * p.phi_min
        kc[K.C_KT] = c.k_T
        kc[K.C_PREGEN] = P_REGEN if p.r_hold_regen else np.inf
        kc[K.C_RMIN] = p.r_factor_min
        kc[K.C_RMAX] = p.r_factor_max
        self._kc = kc
        # resistance-factor adaptation of the dual law (stage_kernel's r vector; off with
        # joint kappa, EKFParams): a1, a4, a5 scale with kappa
        self._r = resistance_vector(p, c, h, (c.a1, c.a4, c.a5))
        self._P = self._diag(p.p0, p.p0_r)
        # the kernel's arguments after the stage's (stage_kernel.*_stage_step)
        self.jit_arrays = (self._x, self._P, self._Q, self._kc, self._F, self._T, self._r,
                           self._out)
        self._set_state(check_state([0.0] * 5 if x0 is None else x0, 'observer.ekf'))

    def _diag(self, d5, d_r):
        return np.diag(np.asarray(tuple(d5) + ((d_r,) if self._joint else ()), dtype=float))

    # -- the public attributes, read from the kernel's arrays (KernelObserver) -------------
    _O_IPRED = (K.O_I1R, K.O_I1I)
    _O_INNOV = (K.O_NA, K.O_NB)
    nis = property(lambda self: float(self._out[K.O_NIS]),
                   doc='normalised innovation squared nu^T S^-1 nu')

    @property
    def S(self):
        """Innovation covariance ((S11, S12), (S12, S22)) of the last update."""
        s11, s12, s22 = self._out[K.O_S11:K.O_S22 + 1].tolist()
        return ((s11, s12), (s12, s22))

    @property
    def P(self) -> np.ndarray:
        """Posterior covariance, 5x5, or 6x6 with joint kappa (a copy: the kernel updates its
        own array in place)."""
        return self._P.copy()

    @property
    def r_factor(self) -> float:
        """Resistance factor kappa: the state x[5] with joint estimation, else the dual law's."""
        return float(self._x[5]) if self._joint else float(self._r[SK.R_KAPPA])

    def _set_state(self, x) -> None:
        self._x[:5] = x                               # joint kappa x[5] keeps its value
        o = self._out
        o[:] = 0.0                                    # innovation, S12, nis
        o[K.O_I1R], o[K.O_I1I] = x[0], x[1]           # i_pred
        o[K.O_S11], o[K.O_S22] = self._r1, self._r2
        self._r[SK.R_K] = 0.0

    def reset(self, x_hat: Sequence[float], P=None) -> None:
        """Restart from ``x_hat``; the covariance becomes diag(p_reset) (or ``P`` if given).

        A swapped-in estimate comes from a converged observer, so the cold-start P0 (large
        flux/speed uncertainty, large early gains) would make the swap bump; p_reset encodes
        "believed to a fraction of a rad/s". With joint kappa (q_r > 0) kappa keeps its value
        (``x_hat`` has none), its variance becomes p_reset_r, and ``P`` is 6x6 (a 5x5 ``P``
        is completed with p_reset_r). Not in the paper (observer swap).
        """
        x = check_state(x_hat, 'observer.ekf')
        if P is None:
            self._P[:] = self._diag(self.params.p_reset, self.params.p_reset_r)
        else:
            P = np.array(P, dtype=float)
            n = self._x.shape[0]
            if P.shape == (5, 5) and n == 6:
                P6 = self._diag([0.0] * 5, self.params.p_reset_r)
                P6[:5, :5] = P
                P = P6
            if P.shape != (n, n) or not np.all(np.isfinite(P)):
                raise ValueError(f'observer.ekf.P: must be a finite {n}x{n} matrix, '
                                 f'got {P.shape}')
            self._P[:] = 0.5 * (P + P.T)
        self._set_state(x)

    def step(self, y_alpha: float, y_beta: float, u_alpha: float, u_beta: float,
             d_alpha: float = 0.0, d_beta: float = 0.0) -> None:
        """Predict over [t_{k-1}, t_k] (eq. 35, 36 first line), update with y_k (eq. 36), then
        the resistance factor (base.resistance_step) unless held.

        The arithmetic is :func:`.stage_kernel.ekf_observer_step` -> :func:`.ekf_kernel.ekf_step`
        (compiled; ekf_model is its readable reference)."""
        SK.ekf_observer_step(self._x, self._P, self._Q, self._kc, self._F, self._T, self._r,
                             y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, self._out)


OBSERVER = ObserverType('ekf', EKFParams, ExtendedKalmanFilter)
