"""Rotor-flux MRAS speed estimator (Schauder 1992): a third observer behind the same interface.

Not in the paper: C. Schauder, "Adaptive speed identification for vector control of induction
motors without rotational transducers", IEEE Trans. Ind. Appl. 28(5), 1992. Two models give the
rotor flux in the stationary frame (complex notation, i = i_s_alpha + j i_s_beta):

* the REFERENCE (voltage) model, which does not contain the speed (paper eq. 2 rows 1-2 solved
  for the flux)::

      dpsi_s/dt = u - Rs i,      phi_v = (Lr/Lm) (psi_s - sigma Ls i)

* the ADAPTIVE (current) model, which does (paper eq. 2 rows 3-4)::

      dphi_i/dt = a4 i + (a5 + j p omega_hat) phi_i

and the speed is adapted until the two agree. With the complex mismatch in the adaptive flux's
frame, dlt = conj(phi_i) (phi_v - phi_i) / |phi_v|^2, the error is

      eps = Im(dlt) + w_sl Tr Re(dlt),   w_sl Tr = Lm Im(conj(phi_i) i) / |phi_i|^2   (estimated slip)

and drives a PI law omega_hat = Kp eps + Ki integral(eps dt).

Why not Schauder's bare cross product Im(dlt) (measured, the first version of this module): a
speed error dw turns the current model in its flux frame by dlt' = -(1/Tr + j w_sl) dlt + j p dw,
so at steady state Im(dlt) = p dw Tr / (1 + (w_sl Tr)^2): the loop gain falls with the load
(w_sl Tr = Lm i_q / |phi_r|, 2-3 while the vehicle accelerates at 40 rad/s^2), the ~10x lower
gain seen on paper.yaml (speed lag 3-7 rad/s on the ramps, pre-fault RMSE 6.5 rad/s). The term
w_sl Tr Re(dlt) restores the static gain p dw Tr at any load (transfer p dw (s + 1/Tr +
w_sl^2 Tr) / ((s + 1/Tr)^2 + w_sl^2), -> p dw / s at high frequency), so the design below holds
motoring and regenerating (w_sl < 0 flips both terms together).

Choices (documented in docs/model.md terms):

* Drift: the pure integrator of the voltage model drifts with any offset. As Schauder does, both
  fluxes pass the same first-order high-pass F(s) = s/(s + omega_c): the voltage model integrates
  with 1/(s + omega_c) (= F(s)/s exactly) and subtracts sigma Ls F(s) i; the current model's flux
  is high-passed the same way before the comparison, so the filter's phase shift, equal on both
  sides, does not bias the speed (it only weakens the comparison below ~omega_c).
* Gains: with the slip-compensated eps, eps ~ p dw / (s + 1/Tr) in the low-slip approximation.
  The PI zero is put on that pole, Ki / Kp = 1/Tr, leaving the loop p Kp / s: a first-order
  speed-estimation loop of bandwidth omega_b = p Kp. Default omega_b = 200 rad/s: a 40 rad/s^2
  ramp is followed a / omega_b = 0.2 rad/s behind, 5x the IOLC speed loop (lambda_w = 40 1/s),
  0.04 rad per sample. The bound that sets it is the FTC: its current model reads a speed error
  through the back-EMF a3 p dw |phi_r|, ~0.25 A per rad/s against the 0.3 A threshold, so the
  ramp lag must stay well below 1 rad/s. Measured (FTC on, 0.5-12 s, speed-est. RMSE / largest
  residual on paper.yaml / on paper_dynamics_fault.yaml, which has no arm delay and no kappa
  adaptation): omega_b = 60: 0.51 rad/s / 0.29 A there, false alarm at 0.79 s; 120: 0.28, false
  alarm at 1.01 s; 150: 0.24 / 0.15 / 0.28 A; 200: 0.23 / 0.13 / 0.21 A; 300: 0.31 (noise) /
  0.09 / 0.16 A.
* Published flux (x_hat[2:4], what the controller orients on and the FTC's current model
  uses): the complementary blend F(s) phi_r(voltage) + (1 - F(s)) phi_i = phi_v + LP(phi_i)
  (Holtz, Proc. IEEE 90(8) 2002: the voltage model where it is good, above omega_c of stator
  frequency; the speed-adapted current model at standstill). The current model alone carries the
  speed lag as an angle error p dw Tr (0.1 rad on the ramps): through the FTC's back-EMF term that
  is a residual of ~0.4 A at 15 rad/s, the false alarm at 0.77 s of the first version.
  Once the FTC has detected (``hold_resistance``, set by the observer stage at detection) the
  published flux is the current model phi_i: the voltage model feeds the corrected measurement
  straight through sigma Ls i into the flux (a3 (Lr/Lm) sigma Ls = 1, so a current error f gives
  a back-EMF error j p omega f in the FTC's model, gain p omega / |a1| = 1.6 at 80 rad/s), which
  closed the fault-reconstruction loop with a gain > 1 (measured: diverged 1 s after detection).
* Measured on paper.yaml (noise, vehicle load, sensor fault at 12 s, Rs/Rr x 1.5 at 14-16 s),
  FTC on, `scripts/sim.sh --observer mras` + `scripts/report.sh`: pre-fault speed-estimation
  RMSE 0.21 rad/s (first version 6.3; LO 0.27, EKF 0.45), flux-estimation RMSE 0.0018 Wb (was
  0.165), no false alarm (was 0.77 s), detection 0.8 ms after the fault, no divergence 0-20 s
  (true states diverged at 9.3 s), post-fault speed-est. RMSE 0.62 rad/s (docs/model.md).
* The FTC's dynamics-fault estimate d (A/s in di/dt) is the stator voltage sigma Ls d = d / g
  the inverter did not apply: the voltage model integrates u + d / g, as the current prediction
  does. paper_dynamics_fault.yaml, FTC on: post-fault speed-est. RMSE 15.2 -> 2.5 rad/s,
  reconstruction error 0.28 -> 0.023, recovered (was not).
* Known limits (why the paper's observers are full-order): the voltage model needs Rs (a stator-
  resistance error biases the flux at low speed) and is weak below ~omega_c of stator frequency;
  currents are not filtered (the estimate's current is the measurement).

Interface (imftc_observers.base): ``x_hat = [y_alpha, y_beta, phi_alpha, phi_beta,
omega_hat]``; ``i_pred`` is the one-step prediction of the current through the full model
(held u, d, omega_hat; the RK4-equivalent Taylor map of base), from the previous measurement and
the published flux (phi_alpha, phi_beta: the blend above), so that the FTC's residual (paper eq. 39) has the same meaning as with the LO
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

    omega_b: float = 200.0    # rad/s: bandwidth of the speed-estimation loop (Kp = omega_b / p)
    omega_c: float = 5.0      # rad/s: corner of the drift-removing high-pass on both fluxes
    # Wb: floor of |phi_v| (and |phi_i|) in the normalisation of eps and of the slip: below it the
    # adaptation gain fades as |phi_v|^2 / phi_min^2, since the speed is unobservable without
    # flux (and the high-passed voltage model has none at standstill). A quarter of phi_ref as
    # the EKF's phi_min. Measured on paper.yaml (omega_b = 200, flux build-up at standstill
    # 0-0.3 s): largest |omega_hat - omega| before 0.5 s 86 rad/s at 0.05 Wb, 1.2 at 0.1, 0.89 at
    # 0.2, 0.71 at 0.3; pre-fault speed-est. RMSE 0.232 / 0.239 / 0.207 / 0.201 rad/s.
    phi_min: float = 0.2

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
        d = complex(d_alpha, d_beta)
        i_pred = self._predict_current(u, d)
        i_mid = 0.5 * (self._y + y)                   # the current over the period
        # reference (voltage) model, integrated through 1/(s + omega_c); the known current-dynamics
        # disturbance d (A/s, the FTC's f_s estimate) is a stator voltage sigma Ls d = d / g
        ec, gc = self._ec, self._gc
        self._psi = ec * self._psi + gc * (u + d / c.g - c.Rs * i_mid)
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
        phi = phi_i if self.hold_resistance else phi_v + self._phi_lp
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
