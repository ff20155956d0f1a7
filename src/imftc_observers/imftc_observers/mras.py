"""Rotor-flux MRAS speed estimator (Schauder 1992): a third observer behind the same interface.

Not in the paper: C. Schauder, "Adaptive speed identification for vector control of induction
motors without rotational transducers", IEEE Trans. Ind. Appl. 28(5), 1992. Two models give the
rotor flux in the stationary frame (complex notation, i = i_s_alpha + j i_s_beta):

* the REFERENCE (voltage) model, which does not contain the speed (paper eq. 2 rows 1-2 solved
  for the flux)::

      dpsi_s/dt = u - Rs i,      phi_v = (Lr/Lm) (psi_s - sigma Ls i)

* the ADAPTIVE (current) model, which does (paper eq. 2 rows 3-4)::

      dphi_i/dt = a4 i + (a5 + j p omega_hat) phi_i

and the speed is adapted until the two agree: the cross product of the fluxes,

      eps = Im(conj(phi_i) phi_v) / |phi_v|^2          (the angle of phi_v ahead of phi_i, rad)

drives a PI law omega_hat = Kp eps + Ki integral(eps dt).

Choices (documented in docs/model.md terms):

* Drift: the pure integrator of the voltage model drifts with any offset. As Schauder does, both
  fluxes pass the same first-order high-pass F(s) = s/(s + omega_c): the voltage model integrates
  with 1/(s + omega_c) (= F(s)/s exactly) and subtracts sigma Ls F(s) i; the current model's flux
  is high-passed the same way before the comparison, so the filter's phase shift, equal on both
  sides, does not bias the speed (it only weakens the comparison below ~omega_c).
* Gains: a speed error dw (mechanical) makes the current-model flux settle at an angle
  p dw Tr behind the true one (its rotor pole -1/Tr; light load), so eps ~ p dw / (s + 1/Tr).
  The PI zero is put on that pole, Ki / Kp = 1/Tr, leaving the loop p Kp / s: a first-order
  speed-estimation loop of bandwidth omega_b = p Kp. Default omega_b = 60 rad/s (the speed loop of
  the IOLC is lambda_w = 40 1/s).
* Known limits (why the paper's observers are full-order): the voltage model needs Rs (a stator-
  resistance error biases the flux at low speed) and is weak below ~omega_c of stator frequency;
  currents are not filtered (the estimate's current is the measurement).

Interface (imftc_observers.base): ``x_hat = [y_alpha, y_beta, phi_i_alpha, phi_i_beta,
omega_hat]``; ``i_pred`` is the one-step prediction of the current through the full model
(held u, d, omega_hat; the RK4-equivalent Taylor map of base), from the previous measurement and
the adaptive flux, so that the FTC's residual (paper eq. 39) has the same meaning as with the LO
and the EKF; ``innovation = y - i_pred``.
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import Optional, Sequence

from imftc_common.checks import finite_number, positive
from .base import Observer, check_state
from .registry import ObserverType


@dataclass(frozen=True)
class MRASParams:
    """MRAS tuning (not in the paper; module docstring)."""

    omega_b: float = 60.0     # rad/s: bandwidth of the speed-estimation loop (Kp = omega_b / p)
    omega_c: float = 5.0      # rad/s: corner of the drift-removing high-pass on both fluxes
    phi_min: float = 0.05     # Wb: floor of |phi_v| in the normalisation of eps (start-up)

    def validate(self, prefix: str = 'observers.mras') -> None:
        for k in ('omega_b', 'omega_c', 'phi_min'):
            finite_number(getattr(self, k), f'{prefix}.{k}', '> 0', positive)


class MRASObserver(Observer):
    """Rotor-flux MRAS (Schauder 1992) on the NOMINAL motor parameters."""

    name = 'mras'

    def __init__(self, motor, Ts: float, params: Optional[MRASParams] = None,
                 x0: Optional[Sequence[float]] = None):
        c = self._setup(motor, Ts, params, MRASParams)
        p = self.params
        h = self.Ts
        self.Kp = p.omega_b / c.p
        self.Ki = self.Kp / c.Tr
        self._lr_lm = c.Lr / c.Lm
        self._lm = c.Lm
        self._sLs = c.sigma * c.Ls
        self._ec = math.exp(-p.omega_c * h)          # exact first-order filter over one period
        self._gc = (1.0 - self._ec) / p.omega_c
        self.reset(x0 if x0 is not None else (0.0,) * 5)

    def reset(self, x_hat: Sequence[float]) -> None:
        """Restart from ``x_hat`` (bumpless swap): the adaptive flux and the speed are taken
        over, the PI integrator holds the speed, the voltage model is aligned on that flux."""
        x = check_state(x_hat, 'observer.mras')
        i = complex(x[0], x[1])
        phi = complex(x[2], x[3])
        self.x_hat = list(x)
        self._y = i
        self._phi_i = phi
        self._phi = phi
        self._phi_lp = 0j                              # high-pass of phi_i starts at phi_i
        self._i_lp = 0j                                # ... and of i at i
        self._psi = phi / self._lr_lm + self._sLs * i  # so that phi_v = phi_i at the restart
        self._integ = x[4]
        self.i_pred = (x[0], x[1])
        self.innovation = (0.0, 0.0)
        self.eps = 0.0
        self.k = 0

    def _predict_current(self, u: complex, d: complex) -> complex:
        """i(t_k) through the full model from (y_{k-1}, phi_i, omega_hat), u and d held."""
        c = self.coeffs
        h = self.Ts
        beta = complex(c.a5, c.p * self.x_hat[4])
        zi, zp = self._y, self._phi
        vi = c.a1 * zi - c.a3 * beta * zp + c.g * u + d
        vp = c.a4 * zi + beta * zp
        wi, wp = vi, vp
        for f in (0.25 * h, h / 3.0, 0.5 * h):        # Horner form of the Taylor map (base)
            wi, wp = vi + f * (c.a1 * wi - c.a3 * beta * wp), vp + f * (c.a4 * wi + beta * wp)
        return zi + h * wi

    def step(self, y_alpha: float, y_beta: float, u_alpha: float, u_beta: float,
             d_alpha: float = 0.0, d_beta: float = 0.0) -> None:
        """Advance one sample (module docstring)."""
        c = self.coeffs
        h = self.Ts
        y = complex(y_alpha, y_beta)
        u = complex(u_alpha, u_beta)
        i_pred = self._predict_current(u, complex(d_alpha, d_beta))
        i_mid = 0.5 * (self._y + y)                   # the current over the period
        # reference (voltage) model, integrated through 1/(s + omega_c)
        ec, gc = self._ec, self._gc
        self._psi = ec * self._psi + gc * (u - c.Rs * i_mid)
        self._i_lp = ec * self._i_lp + (1.0 - ec) * i_mid
        phi_v = self._lr_lm * (self._psi - self._sLs * (y - self._i_lp))
        # adaptive (current) model, exact for the held current and speed
        beta = complex(c.a5, c.p * self.x_hat[4])
        eb = cmath.exp(beta * h)
        phi_i = eb * self._phi_i + (eb - 1.0) / beta * (c.a4 * i_mid)
        self._phi_lp = ec * self._phi_lp + (1.0 - ec) * phi_i
        phi_if = phi_i - self._phi_lp
        # speed adaptation on the angle between the two (high-passed) fluxes
        n2 = max(abs(phi_v), self.params.phi_min) ** 2
        dlt = phi_if.conjugate() * (phi_v - phi_if) / n2
        m2 = max(abs(phi_i), self.params.phi_min) ** 2
        wslTr = self._lm * (phi_i.real * i_mid.imag - phi_i.imag * i_mid.real) / m2
        eps = dlt.imag + wslTr * dlt.real
        self._integ += self.Ki * h * eps
        omega = self.Kp * eps + self._integ
        # published flux: the voltage model above omega_c, the current model below
        phi = phi_v + self._phi_lp
        self._phi_i = phi_i
        self._phi = phi
        self._y = y
        self.eps = eps
        self.phi_v = phi_v                         # diagnostics, like eps
        self.x_hat = [y_alpha, y_beta, phi.real, phi.imag, omega]
        self.i_pred = (i_pred.real, i_pred.imag)
        self.innovation = (y_alpha - i_pred.real, y_beta - i_pred.imag)
        self.k += 1


OBSERVER = ObserverType('mras', MRASParams, MRASObserver)
