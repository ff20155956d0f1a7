"""Adaptive (speed-estimating) Luenberger observer, paper section 4.1, eq. 31-34.

Observer (paper eq. 31), full order on z = [i_s, phi_r], NOMINAL parameters::

    dz_hat/dt = A(omega_hat) z_hat + B u + gamma d + K_L (i_s - i_s_hat)

In complex notation (i = i_s_alpha + j i_s_beta, phi = phi_r_alpha + j phi_r_beta,
w_e = p*omega_hat is the ELECTRICAL speed, p pole pairs; paper eq. 2 written with omega means
w_e), using a2 = -a3*a5::

    A = [[a1, -a3*beta],        beta = a5 + j*w_e,  a5 = -1/Tr
         [a4,  beta   ]]

Gain (paper eq. 32-33), derivation -- Kubota-style pole placement
------------------------------------------------------------------
Sign convention: error e = i_s - i_s_hat (measured minus estimated), correction ``+K_L e``.
The gain is a pair of complex numbers k_i, k_phi acting on the complex current error
(correction of i: k_i*e, of phi: k_phi*e). In real form, with k_i = K1 + j K2 and
k_phi = K3 + j K4::

    K_L = [[K1, K2, K3, K4],
           [-K2, K1, -K4, K3]]^T        (rows i_a, i_b, phi_a, phi_b; columns e_a, e_b)

i.e. the rotation-invariant structure (each 2x2 block [[x, -y], [y, x]]). The characteristic
polynomial of A is ``s^2 - (a1 + beta) s + beta (a1 + a3 a4)`` and that of A - K_L C is
``s^2 - (a1 - k_i + beta) s + beta (a1 - k_i + a3 a4 - a3 k_phi)``. Asking for the roots to be
k times the motor roots (polynomial ``s^2 - k (a1+beta) s + k^2 beta (a1 + a3 a4)``) gives::

    k_i   = (1 - k) (a1 + beta)
    k_phi = ((1 - k^2)(a1 + a3 a4) - k_i) / a3,         with a1 + a3 a4 = -Rs/(sigma Ls)

so, writing D = Rs/(sigma Ls) + (1 - sigma)/(sigma Tr) + 1/Tr = -(a1 + a5)::

    K1 = (k - 1) D                      K2 = -(k - 1) w_e
    K3 = ((k^2 - 1) Rs/(sigma Ls) - K1) / a3        K4 = (k - 1) w_e / a3

Deviations from the printed eq. 32-33 (garbled): the printed second column
[K2, -K1, K4, -K3] is not rotation invariant (it is a reflection); it must be
[-K2, K1, -K4, K3]. The printed K1 bracket has 1/(sigma Ls) where Rs/(sigma Ls) belongs, and
K3 carries the wrong signs/brackets for this error convention. The eigenvalue placement
eig(A - K_L C) = k eig(A) is verified at several speeds in tests/unit/test_observers.py.
k = 1 gives K_L = 0 (open-loop model).

Speed adaptation (paper eq. 34), derivation -- Lyapunov
-------------------------------------------------------
With the error eps_z = z - z_hat and dw = w_e - w_e_hat (true speed constant over the
adaptation transient), the error dynamics are
``d eps_z/dt = (A(w_e) - K_L C) eps_z + j dw [-a3 phi_hat; phi_hat]``. With
``V = eps_z^H eps_z + dw^2 / lambda``::

    dV/dt = eps_z^H ((A-K_L C) + (A-K_L C)^H) eps_z
            + 2 dw [a3 (e_ia phi_hat_b - e_ib phi_hat_a) - (z1 phi_hat_b - z2 phi_hat_a)]
            - 2 dw (d w_e_hat/dt) / lambda

(e_i = i_s - i_s_hat, z = phi_r - phi_hat_r). The cross term vanishes with
``d w_e_hat/dt = lambda [a3 (e_ia phi_hat_b - e_ib phi_hat_a) - (z1 phi_hat_b - z2 phi_hat_a)]``.
The rotor-flux error z is not measurable; as in the standard (Kubota) adaptive observer it is
dropped, leaving the stator-current error. With a proportional term for speed of response and
the factor a3 lambda / p (electrical -> mechanical) absorbed in the gains::

    eps    = e_ia * phi_hat_rb - e_ib * phi_hat_ra              (A.Wb)
    omega_hat = Kp * eps + Ki * integral(eps dt)                (MECHANICAL rad/s, Kp, Ki > 0)

Deviation from the paper: eq. 34 uses the unmeasurable flux error (z1 phi_b - z2 phi_a); note
that the Lyapunov derivation puts a MINUS sign on that term (if the true flux leads the estimate
because omega_hat is too low, z1 phi_b - z2 phi_a < 0), so eq. 34 as printed, with positive
Kp, Ki, would drive omega_hat the wrong way. We use the current error (positive sign), which is
the standard practice.

Discretisation (not in the paper): each step the model is propagated over [t_{k-1}, t_k] with
omega_hat, u and d held, with the RK4-equivalent 4th-order Taylor map (see :mod:`.base`); the
prediction is then corrected with the measurement at t_k::

    z_pred  = Phi(omega_hat_{k-1}) z_{k-1} + Gamma (g u + d)          (K_L = 0 inside the step)
    e_k     = y_k - i_pred
    z_k     = z_pred + Ts K_L(omega_hat_{k-1}) e_k
    omega_hat_k = Kp eps_k + I_k,   I_k = I_{k-1} + Ki Ts eps_k,   eps_k from e_k and phi_pred

The error dynamics are then (I - Ts K_L C) Phi = I + Ts (A - K_L C) + O(Ts^2): the continuous
poles k*lambda(A) map to exp(k lambda Ts) up to O((k lambda Ts)^2) (|k lambda Ts| = 0.13 for
k = 2 at 157 rad/s and Ts = 200 us; pole error 0.5-1.7 %, checked in the tests). omega_hat and
the integrator are clamped to +-omega_max (anti-windup; not in the paper).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from imftc_common.checks import finite_number

from . import lo_kernel as K
from . import stage_kernel as SK
from .base import KernelObserver, check_resistance_params, check_state, resistance_vector
from .registry import ObserverType

__all__ = ['LOParams', 'LuenbergerObserver', 'lo_gains']


@dataclass(frozen=True)
class LOParams:
    """Luenberger-observer configuration (``observer.lo.*``).

    k: observer poles = k x motor poles (eq. 33). The slow (rotor-flux) motor pole is only
       -18 /s at 50 Hz (-11 /s at 35 Hz), so the flux error of a cold start decays with
       k*18 /s: k = 2 halves the convergence time of k = 1.5 (0.11 s vs 0.21 s to 1 % speed
       and 2 % flux at 50 Hz) with still small gains (|Ts K_L| < 0.07 at 157 rad/s) and flux
       noise (5e-4 Wb rms for 0.05 A current noise). Larger k (2.5, 3) converges faster but
       worsens the speed transient at a load step (3.4 / 4.9 rad/s vs 1.3 rad/s).
    Kp, Ki: speed-adaptation PI gains on eps = e_ia phi_b - e_ib phi_a, giving MECHANICAL
       omega_hat in rad/s (units rad/s/(A.Wb) and rad/s^2/(A.Wb)). Tuned for the nominal
       1 kW machine at Ts = 200 us: a 30 rad/s speed offset (true flux) is removed in 15 ms
       (1 %) / 34 ms (0.1 %) without overshoot; a 5 N.m load step gives a 1.3 rad/s (0.9 %)
       transient error; 0.05 A current noise gives ~1.5 rad/s rms speed noise (the price of
       Kp: the proportional path passes the current noise straight to omega_hat; Kp = 20,
       Ki = 1e4 gives 1.0 rad/s noise but a 2.0 rad/s load-step error).
    omega_max: clamp of omega_hat and of the integral state (rad/s, mechanical).
    tau_p: time constant (s) of a first-order low-pass on eps in the PROPORTIONAL path only
       (0 = none). Without it, Kp passes each sample's current noise straight to omega_hat, so
       the speed-estimate noise depends on the sampling (per-sample noise std), not on the
       continuous-time design: halving Ts at the same noise density raises it by ~sqrt(2).
       With tau_p >> Ts the proportional path sees noise of bandwidth 1/(2 tau_p) whatever Ts
       (not in the paper; an anti-aliasing choice). The integral path already averages.
    gamma_r: resistance-factor adaptation rate (1/s, 0 = off, the paper's LO): Rs and Rr
       estimated as kappa x nominal (base.resistance_step, Kubota et al. 1993). Without it a
       +50 % Rs/Rr plant loses 20-30 % of its true rotor flux at standstill and through zero
       speed (the LO's flux is then wrong by the Rs i drop the model misses) and the FTC's
       current model sees a 0.5-1 A residual: false alarm (issue 8, docs/ftc.md).
    r_factor_min, r_factor_max: clamp of kappa.
    """

    k: float = 2.0
    Kp: float = 30.0
    Ki: float = 15000.0
    omega_max: float = 2000.0
    tau_p: float = 0.0
    gamma_r: float = 0.0
    r_factor_min: float = 0.5
    r_factor_max: float = 3.0

    def validate(self, prefix: str = 'observer.lo') -> None:
        """Raise ValueError('observer.lo.<key>: reason')."""
        def num(key):
            return finite_number(getattr(self, key), f'{prefix}.{key}')
        if num('k') <= 0:
            raise ValueError(f'{prefix}.k: pole multiplier must be > 0 (>= 1 for a faster '
                             f'observer than the motor), got {self.k!r}')
        if num('Kp') < 0:
            raise ValueError(f'{prefix}.Kp: must be >= 0, got {self.Kp!r}')
        if num('Ki') < 0:
            raise ValueError(f'{prefix}.Ki: must be >= 0, got {self.Ki!r}')
        if num('omega_max') <= 0:
            raise ValueError(f'{prefix}.omega_max: must be > 0, got {self.omega_max!r}')
        if num('tau_p') < 0:
            raise ValueError(f'{prefix}.tau_p: must be >= 0 (0: no filter), got {self.tau_p!r}')
        check_resistance_params(self, prefix)


def lo_gains(c, k: float, omega: float):
    """Complex LO gains (k_i, k_phi) at MECHANICAL speed omega (paper eq. 33, corrected).

    Real gain matrix: K_L = [[Re k_i, -Im k_i], [Im k_i, Re k_i], [Re k_phi, -Im k_phi],
    [Im k_phi, Re k_phi]] (rows i_a, i_b, phi_a, phi_b; columns e_a, e_b).
    """
    beta = complex(c.a5, c.p * omega)
    k_i = (1.0 - k) * (c.a1 + beta)
    k_phi = ((1.0 - k * k) * (c.a1 + c.a3 * c.a4) - k_i) / c.a3
    return k_i, k_phi


class LuenbergerObserver(KernelObserver):
    """Adaptive Luenberger observer (paper eq. 31-34; corrections documented in the module)."""

    name = 'lo'

    def __init__(self, motor, Ts: float, params: Optional[LOParams] = None,
                 x0: Optional[Sequence[float]] = None):
        c = self._setup(motor, Ts, params, LOParams)
        p = self.params
        # constants of the hot path (lo_kernel's c vector)
        self._pp = float(c.p)
        self._h = self.Ts
        self._h2 = self.Ts / 2.0
        self._h3 = self.Ts / 3.0
        self._h4 = self.Ts / 4.0
        one_k = 1.0 - p.k
        self._ki_re = one_k * (c.a1 + c.a5) * self.Ts        # Ts * Re(k_i)
        self._ki_im = one_k * self.Ts                        # Ts * Im(k_i) / w_e
        self._kphi_c = ((1.0 - p.k * p.k) * (c.a1 + c.a3 * c.a4)) / c.a3 * self.Ts
        self._inv_a3 = 1.0 / c.a3
        self._Kp = float(p.Kp)
        self._KiTs = float(p.Ki) * self.Ts
        # exact discretisation of the first-order low-pass (1 when tau_p = 0: no filter)
        self._lp = 1.0 - math.exp(-self.Ts / p.tau_p) if p.tau_p > 0 else 1.0
        self._wmax = float(p.omega_max)
        kc = np.zeros(K.CONST_LEN)
        kc[K.C_A3], kc[K.C_G], kc[K.C_P] = c.a3, c.g, self._pp
        kc[K.C_H], kc[K.C_H2], kc[K.C_H3], kc[K.C_H4] = self._h, self._h2, self._h3, self._h4
        kc[K.C_KI_IM], kc[K.C_INV_A3], kc[K.C_KP] = self._ki_im, self._inv_a3, self._Kp
        kc[K.C_KITS], kc[K.C_LP], kc[K.C_WMAX] = self._KiTs, self._lp, self._wmax
        self._kc = kc
        self._s = np.zeros(K.STATE_LEN)
        self._x = self._s[:5]             # x_hat: i, phi, omega_hat (view)
        self._out = np.zeros(K.OUT_LEN)
        # resistance-factor adaptation (stage_kernel's r vector): a1, a4, a5 and both gains
        # are proportional to kappa
        self._r = resistance_vector(p, c, self.Ts, (c.a1, c.a4, c.a5, self._ki_re,
                                                    self._kphi_c))
        # the kernel's arguments after the stage's (stage_kernel.*_stage_step)
        self.jit_arrays = (self._s, self._kc, self._r, self._out)
        self.reset([0.0] * 5 if x0 is None else x0)

    # -- the public attributes, read from the kernel's arrays (KernelObserver) -------------
    _O_IPRED = (K.O_IPR, K.O_IPI)
    _O_INNOV = (K.O_ER, K.O_EI)
    eps = property(lambda self: float(self._out[K.O_EPS]),
                   doc='speed-adaptation error e_ia phi_b - e_ib phi_a (eq. 34, A.Wb)')

    # ------------------------------------------------------------------------------------
    def reset(self, x_hat: Sequence[float]) -> None:
        """Restart from ``x_hat`` (bumpless swap): the PI integral is set to omega so that
        omega_hat = Kp*0 + I = omega is continuous; the next step's jump is only Kp*eps_k."""
        x = check_state(x_hat, 'observer.lo')
        w = max(-self._wmax, min(self._wmax, x[4]))
        st = self._s
        st[K.S_IR], st[K.S_II], st[K.S_PR], st[K.S_PI] = x[0], x[1], x[2], x[3]
        st[K.S_W] = w
        st[K.S_INT] = w
        st[K.S_EPSF] = 0.0
        o = self._out
        o[:] = 0.0                                    # innovation, eps
        o[K.O_IPR], o[K.O_IPI] = x[0], x[1]           # i_pred
        self._r[SK.R_K] = 0.0
        SK.lo_set_r_factor(self._kc, self._r, 1.0)

    @property
    def integral_state(self) -> float:
        """PI integral part I (rad/s): omega_hat = Kp*eps + I."""
        return float(self._s[K.S_INT])

    def gain_matrix(self, omega: Optional[float] = None):
        """Real 4x2 gain K_L (list of rows) at mechanical speed omega (default omega_hat)."""
        k_i, k_phi = lo_gains(self.coeffs, self.params.k,
                              float(self._s[K.S_W]) if omega is None else omega)
        return [[k_i.real, -k_i.imag], [k_i.imag, k_i.real],
                [k_phi.real, -k_phi.imag], [k_phi.imag, k_phi.real]]

    def step(self, y_alpha: float, y_beta: float, u_alpha: float, u_beta: float,
             d_alpha: float = 0.0, d_beta: float = 0.0) -> None:
        """Predict over [t_{k-1}, t_k] (RK4-equivalent map, omega_hat held), correct with y_k
        (eq. 31 with the eq. 33 gain), adapt omega_hat (eq. 34 with the current error), then
        the resistance factor (base.resistance_step) unless held.

        Compiled: :func:`.stage_kernel.lo_observer_step` -> :func:`.lo_kernel.lo_step` (Horner
        form of z + h (I + hA/2 + h^2A^2/6 + h^3A^3/24) f, gains at omega_hat_{k-1} scaled by
        Ts, PI current-error speed law with the low-pass on eps, omega clamped to omega_max)."""
        SK.lo_observer_step(self._s, self._kc, self._r, y_alpha, y_beta, u_alpha, u_beta,
                            d_alpha, d_beta, self._out)


OBSERVER = ObserverType('lo', LOParams, LuenbergerObserver)
