"""Input-output linearization controller (IOLC) of rotor-flux modulus and speed (paper section 3).

Scalar code (``math``; the step, build-up law included, compiled with numba,
:mod:`.iolc_kernel`); no ROS import. The controller sees the state
``x = (i_sa, i_sb, phi_ra, phi_rb, omega)`` (an observer's estimate, or the true state in
tests) and returns the stator-voltage vector
``(u_alpha, u_beta)`` held over one sample period Ts.

Model (``imftc_plant.motor.derivatives``; omega is MECHANICAL, w_e = p*omega)::

    di_sa  = a1 i_sa + a2 phi_ra + a3 w_e phi_rb + g u_a
    di_sb  = a1 i_sb - a3 w_e phi_ra + a2 phi_rb + g u_b
    dphi_ra = a4 i_sa + a5 phi_ra - w_e phi_rb
    dphi_rb = a4 i_sb + w_e phi_ra + a5 phi_rb
    J domega = k_T f2 - T_L - f_v omega,          k_T = (3/2) p Lm/Lr

with (paper, below eq. 23) ``f1 = i_sa phi_ra + i_sb phi_rb``, ``f2 = i_sb phi_ra - i_sa phi_rb``,
``f3 = i_sa^2 + i_sb^2``, and ``y1 = phi_ra^2 + phi_rb^2`` (paper eq. 19 calls it phi_r).

Lie derivatives, derived here from that model (T_L constant; see ``lie_derivatives``)::

    dy1  = 2 a4 f1 + 2 a5 y1                                   (the w_e terms cancel)
    ddy1 = 2 a4^2 f3 + (2 a1 a4 + 6 a4 a5) f1 + 2 a4 w_e f2 + (2 a2 a4 + 4 a5^2) y1
           + 2 a4 g (phi_ra u_a + phi_rb u_b)
    dy2  = (k_T f2 - T_L - f_v omega)/J
    ddy2 = (k_T/J) [(a1 + a5) f2 - w_e f1 - a3 w_e y1] - (f_v/J) dy2
           + (k_T g/J) (phi_ra u_b - phi_rb u_a)

    E(x) = [[ 2 a4 g phi_ra,     2 a4 g phi_rb   ],
            [ -(k_T g/J) phi_rb, (k_T g/J) phi_ra ]],   det E = 2 a4 g^2 (k_T/J) y1

Corrections against the printed paper (each is checked against finite differences of the model in
``tests/unit/test_iolc.py``):

* eq. 20: ``L_f h1 = 2 a5 Lm f1 - 2 a5 phi_r`` has both signs flipped; since a4 = Lm/Tr = -a5 Lm,
  the correct form is ``2 a4 f1 + 2 a5 y1 = -2 a5 Lm f1 + 2 a5 y1``.
* eq. 21: ``2 a4 a5 Lm f3`` -> ``+2 a4^2 f3`` (= -2 a4 a5 Lm f3); ``-(2 a1 a4 + 6 a4 a5) f1`` ->
  ``+(...)``; ``(4/Tr a5 + 2 a2 a4)`` -> ``(4 a5^2 + 2 a2 a4)`` (4/Tr a5 = -4 a5^2); the speed
  term needs the electrical speed: ``2 a4 omega f2`` -> ``2 a4 p omega f2``. The input row
  ``2 a2 Lr phi`` is correct (a2 Lr = a4 g).
* eq. 22-23: the torque constant is ``(3/2) p Lm/Lr`` (amplitude-invariant Clarke), not
  ``p Lm/Lr``; the undefined ``c_r`` is the load torque T_L (plus our viscous friction f_v omega);
  in eq. 23 ``+ pLm/(JLr) omega f1`` -> ``- k_T/J p omega f1`` and ``-(a1 + a5) f2`` -> ``+``; the
  flux term ``-pLm^2/(JLr^2) omega/(sigma Ls) phi_r`` equals ``-(k_T/J) a3 p omega y1`` once k_T
  and p are fixed; friction adds ``-(f_v/J) dy2``.
* eq. 26: ``det E = 2 a2 Lr/(sigma Ls) phi_r`` misses the factor k_T/J of the second row; the
  correct determinant is ``2 a4 g^2 (k_T/J) y1``: E is singular only at zero flux.

Because det E depends only on the flux, E^-1 is explicit: with ``w = v - L_f^2 h``::

    u = [phi_ra, phi_rb] w1/(2 a4 g y1) + [-phi_rb, phi_ra] w2 J/(k_T g y1)

i.e. w1 acts along the rotor flux and w2 perpendicular to it (paper eq. 28, written out).

Unknown load torque and integral action (not in the paper). The controller has no torque sensor,
so dy2 is computed with T_L = 0: ``dy2_model = dy2 + T_L/J``. Because T_L only enters ddy2 through
the friction, the true output obeys ``ddy2 = v2 + f_v T_L/J^2``; with the PD law of eq. 30 the
speed error e = omega_ref - omega then satisfies
``e'' + k2 e' + k1 e = T_L (k2 - f_v/J)/J``, a steady error ``T_L (k2 - f_v/J)/(J k1)`` which for
lambda_w = 40 1/s (double pole: k2 = 80, k1 = 1600) and rated T_L = 5 N.m is 71 rad/s (the model
velocity is off by T_L/J = 1429 rad/s^2). With
``v = r'' + k2 (r' - y'_model) + k1 (r - y) + k0 z``, ``z' = r - y``:
``z''' + k2 z'' + k1 z' + k0 z = T_L (k2 - f_v/J)/J`` so, the polynomial being Hurwitz, z tends to
``T_L (k2 - f_v/J)/(J k0)`` and e = z' -> 0 for any constant T_L: the integrator absorbs the load
(and ``T_L ~ J k0 z/(k2 - f_v/J)`` at steady state). The same holds on y1 for any constant
model mismatch. Price of the model velocity: a load step Delta T_L is a step
``k2 Delta T_L/J`` on the third-order error loop, e(t) = (k2 dT_L/J) t^2 exp(-lambda t)/2, a speed
dip of at most ``0.81 dT_L/(J lambda_w)`` (11.6 rad/s for 2 N.m at lambda_w = 40) at t = 2/lambda_w.
Gains: triple real pole at -lambda, ``k2 = 3 lambda, k1 = 3 lambda^2, k0 = lambda^3``
(lambda_phi for y1, lambda_w for y2); with integral=False the PD gains of eq. 29-30 use a double
pole (``k2 = 2 lambda, k1 = lambda^2``). Anti-windup: conditional integration (clamping): on a
step whose voltage vector is saturated an integrator is only updated if that reduces its magnitude
(e z < 0; it unwinds towards 0, never past it). A plain freeze is not enough: after a speed step
the integrator charged before the limit is reached would stay frozen and hold the drive at the
voltage-limited speed for ever.

Voltage limit (not in the paper). A two-level inverter with DC link Vdc (default 540 V, i.e. a
400 V three-phase rectified bus) under SVPWM produces, in its linear region, any vector with
``|u| <= Vdc/sqrt(3)`` (311.8 V) in amplitude-invariant alpha-beta. A larger request is scaled
down to that magnitude keeping its angle.

Discretisation (not in the paper). The voltage is held over [t_k, t_k + Ts] while the flux (and the
whole electrical pattern) rotates at the synchronous speed
``omega_s = (phi_ra dphi_rb - phi_rb dphi_ra)/y1``. The continuous-time law of eq. 28 computed at
t_k is therefore, on average over the period, applied omega_s Ts/2 behind the flux: at
omega_s ~ 290 rad/s and Ts = 200 us that is a 1.7 deg error on a ~280 V vector, a ~8 V component
in the wrong axis. With zoh_compensation=True the computed vector is rotated forward by
``omega_s Ts/2`` (sample-centred, exact for the fundamental to O((omega_s Ts)^2)).

Start-up (not in the paper). At |phi_r| ~ 0 E is singular (the flux direction is undefined), so
while |phi_r| < phi_min the controller runs a flux-build-up law instead: a proportional current
loop that drives a DC magnetising current ``i_d* = max(phi_ref, 4 phi_min)/Lm`` along the current
flux direction (alpha axis while the flux is ~0) and zero current in quadrature (no torque);
``u_d = Rs i_d* + K_b (i_d* - i_d)``, ``u_q = -K_b i_q`` with ``K_b = sigma Ls * 500 1/s``.
IOLC takes over once |phi_r| >= phi_min and hands back only if |phi_r| < phi_min/2 (hysteresis).
Integrators are frozen during build-up. In IOLC mode the flux reference is floored at phi_min
(derivatives zeroed while floored), so phi_ref = 0 holds a small flux instead of driving the
controller back and forth between the two laws.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imftc_common.checks import finite_number, positive
from imftc_common.motor_params import MotorCoeffs, MotorParams
from imftc_control import iolc_kernel as K
from imftc_control.iolc_kernel import limit_voltage  # noqa: F401  (the one definition)

_BUILDUP_BANDWIDTH = 500.0  # 1/s, current-loop bandwidth of the flux-build-up law
_BUILDUP_FLUX_FACTOR = 4.0  # build-up flux target >= 4 phi_min


@dataclass(frozen=True)
class IOLCParams:
    """Controller parameters (config section ``controller``). Not in the paper except eq. 29-30.

    lambda_phi, lambda_w: closed-loop pole (1/s) of the flux-square and speed channels (triple
    pole with integral action, double pole without). Vdc: DC-link voltage (V), |u| <= Vdc/sqrt(3).
    integral: integral action (absorbs the unknown T_L). zoh_compensation: rotate the held voltage
    forward by omega_s Ts/2. phi_min: flux modulus (Wb) below which the build-up law runs.
    """

    lambda_phi: float = 150.0
    lambda_w: float = 40.0
    Vdc: float = 540.0
    integral: bool = True
    zoh_compensation: bool = True
    phi_min: float = 0.05

    def validate(self, prefix: str = 'controller') -> None:
        """Raise ValueError('controller.<key>: reason') for an unusable value."""
        for key in ('lambda_phi', 'lambda_w', 'Vdc', 'phi_min'):
            finite_number(getattr(self, key), f'{prefix}.{key}', '> 0', positive)
        for key in ('integral', 'zoh_compensation'):
            v = getattr(self, key)
            if not isinstance(v, bool):
                raise ValueError(f'{prefix}.{key}: must be a bool, got {v!r}')

    def gains(self):
        """(k2, k1, k0) for the flux and the speed channel: pole placement, not in the paper.

        Triple pole at -lambda with integral action: (s + l)^3 = s^3 + 3 l s^2 + 3 l^2 s + l^3;
        double pole without (paper eq. 29-30 PD law): (s + l)^2, k0 = 0.
        """
        out = []
        for lam in (self.lambda_phi, self.lambda_w):
            if self.integral:
                out.append((3.0 * lam, 3.0 * lam * lam, lam ** 3))
            else:
                out.append((2.0 * lam, lam * lam, 0.0))
        return tuple(out)


def lie_derivatives(c: MotorCoeffs, i_sa, i_sb, phi_ra, phi_rb, omega, T_L=0.0):
    """Outputs, first derivatives, L_f^2 h and E(x) (paper eq. 19-25, corrected, see module doc).

    Returns ``(y1, y2, dy1, dy2, Lf2h1, Lf2h2, E11, E12, E21, E22)`` so that
    ``[ddy1, ddy2] = [Lf2h1, Lf2h2] + E [u_a, u_b]`` (paper eq. 24) for a constant T_L.
    """
    w_e = c.p * omega
    f1 = i_sa * phi_ra + i_sb * phi_rb
    f2 = i_sb * phi_ra - i_sa * phi_rb
    f3 = i_sa * i_sa + i_sb * i_sb
    y1 = phi_ra * phi_ra + phi_rb * phi_rb
    a1, a2, a3, a4, a5, g = c.a1, c.a2, c.a3, c.a4, c.a5, c.g
    kJ = c.k_T / c.J
    dy1 = 2.0 * a4 * f1 + 2.0 * a5 * y1
    dy2 = kJ * f2 - (T_L + c.f_v * omega) / c.J
    L1 = (2.0 * a4 * a4 * f3 + (2.0 * a1 * a4 + 6.0 * a4 * a5) * f1 + 2.0 * a4 * w_e * f2
          + (2.0 * a2 * a4 + 4.0 * a5 * a5) * y1)
    L2 = kJ * ((a1 + a5) * f2 - w_e * f1 - a3 * w_e * y1) - c.f_v / c.J * dy2
    e1 = 2.0 * a4 * g
    e2 = kJ * g
    return (y1, omega, dy1, dy2, L1, L2, e1 * phi_ra, e1 * phi_rb, -e2 * phi_rb, e2 * phi_ra)


class IOLC:
    """Discrete IOLC of y1 = |phi_r|^2 and y2 = omega (paper eq. 28-30 + integral action).

    ``step(x, ref)`` with ``x = (i_sa, i_sb, phi_ra, phi_rb, omega[, ...])`` and
    ``ref = (omega_ref, d_omega_ref, dd_omega_ref, phi_ref, d_phi_ref, dd_phi_ref)`` (phi_ref in
    Wb) returns ``(u_alpha, u_beta)`` to hold over the next Ts. After each call: ``saturated``
    (voltage limited), ``y1`` (= |phi_r|^2, Wb^2), ``y2`` (= omega), ``buildup`` (flux-build-up law
    active), ``z_phi``/``z_w`` (integrator states).
    """

    def __init__(self, motor: MotorParams, Ts: float, params: IOLCParams | None = None):
        motor.validate()
        params = IOLCParams() if params is None else params
        params.validate()
        finite_number(Ts, 'controller.Ts', '> 0', positive)
        self.motor = motor
        self.params = params
        self.Ts = float(Ts)
        c = motor.coefficients()
        self.coeffs = c
        self._c = (c.a1, c.a2, c.a3, c.a4, c.a5, float(c.p), c.k_T / c.J, c.f_v / c.J)
        self._inv1 = 1.0 / (2.0 * c.a4 * c.g)       # w1 -> voltage along the flux (times 1/|phi|)
        self._inv2 = c.J / (c.k_T * c.g)            # w2 -> voltage across the flux
        self.Vmax = params.Vdc / math.sqrt(3.0)
        (self._k2p, self._k1p, self._k0p), (self._k2w, self._k1w, self._k0w) = params.gains()
        self._half_Ts = 0.5 * self.Ts if params.zoh_compensation else 0.0
        self._phi_min = params.phi_min
        self._y1_on = params.phi_min ** 2
        self._y1_off = 0.25 * self._y1_on
        self._Kb = c.sigma * c.Ls * _BUILDUP_BANDWIDTH
        kc = np.zeros(K.CONST_LEN)
        (kc[K.C_A1], kc[K.C_A2], kc[K.C_A3], kc[K.C_A4], kc[K.C_A5], kc[K.C_P], kc[K.C_KJ],
         kc[K.C_FJ]) = self._c
        kc[K.C_PHI_MIN], kc[K.C_Y1_ON] = self._phi_min, self._y1_on
        kc[K.C_K2P], kc[K.C_K1P], kc[K.C_K0P] = self._k2p, self._k1p, self._k0p
        kc[K.C_K2W], kc[K.C_K1W], kc[K.C_K0W] = self._k2w, self._k1w, self._k0w
        kc[K.C_INV1], kc[K.C_INV2], kc[K.C_HALF_TS] = self._inv1, self._inv2, self._half_Ts
        kc[K.C_VMAX], kc[K.C_TS] = self.Vmax, self.Ts
        kc[K.C_INTEGRAL] = 1.0 if params.integral else 0.0
        kc[K.C_Y1_OFF], kc[K.C_RS], kc[K.C_LM] = self._y1_off, motor.Rs, motor.Lm
        kc[K.C_KB] = self._Kb
        kc[K.C_I_FLOOR] = _BUILDUP_FLUX_FACTOR * params.phi_min
        self._kc = kc
        self._st = np.zeros(K.STATE_LEN)  # the kernel's: integrators, build-up, saturated, y1, y2
        self._out = np.zeros(3)
        self.reset()

    @property
    def z_phi(self) -> float:
        """Integral of the flux-output error y1_ref - y1 (Wb^2 s)."""
        return float(self._st[K.S_ZPHI])

    @z_phi.setter
    def z_phi(self, v: float) -> None:
        self._st[K.S_ZPHI] = v

    @property
    def z_w(self) -> float:
        """Integral of the speed error omega_ref - omega (rad)."""
        return float(self._st[K.S_ZW])

    @z_w.setter
    def z_w(self, v: float) -> None:
        self._st[K.S_ZW] = v

    def _flag(i):
        return property(lambda self: bool(self._st[i]),
                        lambda self, v: self._st.__setitem__(i, 1.0 if v else 0.0))

    def _value(i):
        return property(lambda self: float(self._st[i]),
                        lambda self, v: self._st.__setitem__(i, v))

    buildup = _flag(K.S_BUILDUP)      # flux-build-up law active
    saturated = _flag(K.S_SAT)        # voltage limited on the last step
    y1 = _value(K.S_Y1)               # |phi_r|^2 of the last step (Wb^2)
    y2 = _value(K.S_Y2)               # omega of the last step (rad/s)
    del _flag, _value

    def reset(self) -> None:
        """Clear integrators and flags (back to the build-up law until |phi_r| >= phi_min)."""
        self.z_phi = 0.0
        self.z_w = 0.0
        self.saturated = False
        self.buildup = True
        self.y1 = 0.0
        self.y2 = 0.0

    def step(self, x, ref):
        """One control period: paper eq. 28 with v from eq. 29-30 + integral, limit, ZOH shift."""
        # build-up law or eq. 28-30 + integral action, ZOH rotation, limit: compiled
        # (iolc_kernel.iolc_step)
        o = self._out
        K.iolc_step(x[0], x[1], x[2], x[3], x[4], *ref, self._kc, self._st, o)
        ua, ub, _ = o.tolist()
        return ua, ub
