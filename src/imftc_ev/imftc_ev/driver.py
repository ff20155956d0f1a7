"""Driver request: motor speed and rotor-flux references with two derivatives (paper eq. 29-30).

Pure stdlib; no ROS import. The IOLC outer loops (paper eq. 29, 30) need ``phi_ref, dphi_ref,
ddphi_ref`` and ``omega_ref, domega_ref, ddomega_ref``; the paper does not say how the references
are generated, so this module is our design.

Speed reference
---------------
The configured profile is piecewise linear through points ``(t_j, w_j)`` (held at ``w_0`` before
``t_0`` and at the last value after the last point). Written as a sum of ramps,
``r(t) = w_0 + sum_j ds_j ramp(t - t_j)`` with ``ds_j`` the slope change at corner ``t_j``, every
ramp is replaced by a smoothed ramp ``S(t - t_j)`` whose slope rises with a cubic smoothstep over
the blend time ``T_b = smoothing``::

    x = u/T_b in [0, 1]:  S = T_b (x^3 - x^4/2),  S' = 3x^2 - 2x^3,  S'' = 6 x (1 - x) / T_b
    u >= T_b:             S = u - T_b/2,          S' = 1,            S'' = 0

So ``omega_ref`` is C2 (``S''`` is continuous and vanishes at both ends of the blend), equal to
``w_0`` with zero derivatives up to ``t_0`` (a standstill start is exactly at rest), reaches each
plateau exactly ``T_b`` after its corner, and is the raw profile delayed by ``T_b/2`` on steady
ramps. It is the raw profile convolved with the causal unit-area kernel ``S''``, hence
``|domega_ref| <= max |raw slope|`` and ``|ddomega_ref| <= 1.5 max|ds_j| / T_b`` for isolated
corners (600 rad/s^3 for a 40 rad/s^2 corner with T_b = 0.1 s). Overlapping blends (segments
shorter than T_b) are still exact superpositions, they just do not reach the intermediate value.
``smoothing = 0`` gives the raw profile (first derivative discontinuous, second derivative zero).

Flux reference
--------------
``phi_ref(t) = phi_ref * s(t / flux_rise_time)`` with the quintic smoothstep
``s = 10x^3 - 15x^4 + 6x^5`` (s, s', s'' = 0 at x = 0 and s = 1, s', s'' = 0 at x = 1): from 0 at
t = 0 to phi_ref at t = flux_rise_time, C2. ``flux_rise_time = 0`` means a pre-magnetised machine
(phi_ref constant for all t). The value is the flux MODULUS in Wb; if a controller uses the
paper's squared output h1 = phi_ra^2 + phi_rb^2 (eq. 19), its reference is phi^2 with derivatives
2 phi phi' and 2 (phi'^2 + phi phi''). Note the IOLC decoupling matrix is singular at phi_r = 0
(eq. 26), which the t = 0 reference reaches; the controller has to handle the start-up.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imftc_common.checks import finite_number, is_finite_number
from imftc_ev import ev_kernel as K

__all__ = ['ReferenceParams', 'Driver', 'DEFAULT_POINTS']

# Scenario: flux builds 0 -> 0.3 s; 0 -> 100 rad/s in 2.5 s (40 rad/s^2), 100 -> 140 rad/s at
# 40 rad/s^2, 140 -> 80 rad/s at 40 rad/s^2, then constant through the fault window (t = 12 s,
# Rs/Rr +50 % at 14-16 s, paper section 6) to 20 s.
DEFAULT_POINTS = ((0.0, 0.0), (0.5, 0.0), (3.0, 100.0), (6.0, 100.0), (7.0, 140.0),
                  (9.0, 140.0), (10.5, 80.0), (20.0, 80.0))


def _as_points(points):
    """Normalise pairs to a tuple of (float, float); bad input is left for validate()."""
    try:
        return tuple((float(t), float(w)) for t, w in points)
    except (TypeError, ValueError):
        return points


@dataclass(frozen=True)
class ReferenceParams:
    """Driver reference parameters (all SI). Not in the paper (it gives no reference generator).

    points: ((t, omega_ref), ...) piecewise-linear motor speed request, t strictly increasing (s,
    rad/s mechanical). phi_ref: rotor-flux modulus (Wb). flux_rise_time: flux build-up time (s,
    >= 0). smoothing: corner blend time T_b (s, >= 0).
    """

    points: tuple = DEFAULT_POINTS
    phi_ref: float = 0.8
    flux_rise_time: float = 0.3
    smoothing: float = 0.1

    def __post_init__(self):
        object.__setattr__(self, 'points', _as_points(self.points))

    def validate(self, prefix: str = 'driver') -> None:
        """Raise ValueError('driver.<key>: reason'). Not in the paper."""
        pts = self.points
        if not isinstance(pts, tuple) or len(pts) < 1 or not all(
                isinstance(p, tuple) and len(p) == 2 for p in pts):
            raise ValueError(f'{prefix}.points: must be a non-empty sequence of (t, omega_ref) '
                             f'pairs, got {pts!r}')
        for i, (t, w) in enumerate(pts):
            if not (is_finite_number(t) and is_finite_number(w)):
                raise ValueError(f'{prefix}.points: point {i} must be finite, got {(t, w)!r}')
            if i > 0 and not t > pts[i - 1][0]:
                raise ValueError(f'{prefix}.points: times must be strictly increasing, point {i} '
                                 f't={t!r} <= {pts[i - 1][0]!r}')
        for key, lo_ok in (('phi_ref', lambda v: v > 0), ('flux_rise_time', lambda v: v >= 0),
                           ('smoothing', lambda v: v >= 0)):
            finite_number(getattr(self, key), f'{prefix}.{key}',
                          '> 0' if key == 'phi_ref' else '>= 0', lo_ok)



class Driver:
    """Deterministic reference generator; ``reference(t)`` is a pure function of t.

    The arithmetic is compiled (:mod:`.ev_kernel` speed, flux) on the array ``dc`` built here
    (the constants and the corner arrays, ev_kernel's layout)."""

    __slots__ = ('params', 'dc')

    def __init__(self, params: ReferenceParams):
        params.validate()
        self.params = params
        pts = params.points
        Tb = float(params.smoothing)
        tc, ds = [], []
        prev = 0.0
        for j, (t, w) in enumerate(pts):
            s = (pts[j + 1][1] - w) / (pts[j + 1][0] - t) if j + 1 < len(pts) else 0.0
            if s != prev:
                tc.append(t)
                ds.append(s - prev)
            prev = s
        P_ds, P_c = [0.0], [0.0]
        for t, d in zip(tc, ds):
            P_ds.append(P_ds[-1] + d)
            P_c.append(P_c[-1] + d * (t + 0.5 * Tb))
        Tf = float(params.flux_rise_time)
        n = len(tc)
        dc = np.zeros(K.D_LEN + 5 * n + 2)
        dc[K.D_W0] = pts[0][1]
        dc[K.D_TB] = Tb
        dc[K.D_INV_TB] = 1.0 / Tb if Tb > 0 else 0.0
        dc[K.D_PHI] = float(params.phi_ref)
        dc[K.D_TF] = Tf
        dc[K.D_INV_TF] = 1.0 / Tf if Tf > 0 else 0.0
        dc[K.D_N] = n
        o_tc, o_te, o_ds, o_pd, o_pc = K.driver_offsets(n)
        dc[o_tc:o_tc + n] = tc
        dc[o_te:o_te + n] = [t + Tb for t in tc]
        dc[o_ds:o_ds + n] = ds
        dc[o_pd:o_pd + n + 1] = P_ds
        dc[o_pc:o_pc + n + 1] = P_c
        self.dc = dc

    @property
    def t_settled(self) -> float:
        """Time after which the speed reference is constant (last corner + blend). Not in paper."""
        n = int(self.dc[K.D_N])
        return float(self.dc[K.driver_offsets(n)[1] + n - 1]) if n else self.params.points[0][0]

    def speed(self, t: float):
        """(omega_ref, d omega_ref/dt, d2 omega_ref/dt2) at t (rad/s, rad/s^2, rad/s^3); eq. 30.

        Compiled: :func:`.ev_kernel.speed`."""
        return K.speed(t, self.dc)

    def flux(self, t: float):
        """(phi_ref, d phi_ref/dt, d2 phi_ref/dt2) at t (Wb, Wb/s, Wb/s^2); paper eq. 29.

        Compiled: :func:`.ev_kernel.flux`."""
        return K.flux(t, self.dc)

    def reference(self, t: float):
        """(omega_ref, d_omega_ref, dd_omega_ref, phi_ref, d_phi_ref, dd_phi_ref) at time t.

        Inputs of the IOLC outer loops, paper eq. 29 (flux) and eq. 30 (speed).
        """
        w, dw, ddw = self.speed(t)
        p, dp, ddp = self.flux(t)
        return w, dw, ddw, p, dp, ddp
