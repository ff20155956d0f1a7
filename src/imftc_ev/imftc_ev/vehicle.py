"""Longitudinal electric-vehicle load seen by one traction motor (paper section 2.2, eq. 12-18).

Pure stdlib (``math``); no ROS import. SI units; symbols follow the paper's Table 1.

Structure
---------
The paper's vehicle has "independently equipped motors to drive each wheel". We simulate ONE of
``n_driven`` identical driven corners (each with its own 1 kW motor and gear); all corners get
the same reference, so they all deliver the same tyre force ``F_L`` and eq. 13 becomes

    M_v dV_v/dt = n_driven F_L - F_r              (paper eq. 13 with n_driven corners)

``n_driven = 1, load_share = 1`` is the paper's literal single-wheel form (N = vehicle weight).

* Wheel (eq. 12, 14): the wheel is rigidly geared to the motor shaft, ``omega_w = omega / G`` and
  ``V_w = R_w omega_w``. Eq. 12 ``J_w domega_w/dt = T_m - T_L`` referred to the shaft through a
  lossless gear (``T_m = G (T_e - J domega/dt - f_v omega)``) gives

      (J + J_w/G^2) domega/dt = T_e - T_L - f_v omega,   T_L = F_L R_w / G.

  So the motor plant (another process) integrates the shaft, ADDS
  ``imftc_common.vehicle_params.shaft_inertia(params)`` = ``J_w/G^2`` to the motor inertia J,
  and applies the load torque ``T_L`` returned by :meth:`Vehicle.step`. ``T_L`` is the reaction
  of the tyre force on the shaft (positive when the road pushes back on a driving wheel, i.e. it
  opposes a positive motor torque).
* Tyre (eq. 15, 16): ``F_L = mu(lambda) N`` with the Pacejka Magic Formula
  ``mu = D sin(C atan(B lambda - E (B lambda - atan(B lambda))))`` and N the normal load on the
  driven wheel, ``N = load_share M_v g cos(alpha)``.
  The paper's slip ``(V_w - V_v)/V_w`` divides by zero at standstill and, in braking
  (V_w < V_v), can reach -infinity; we use the standard guarded form
  ``lambda = (V_w - V_v) / max(|V_w|, |V_v|, v_eps)``: traction and braking are both bounded
  (|lambda| <= 1 when both speeds have the same sign) and below ``v_eps`` the tyre becomes a
  linear damper ``F_L ~ B C D N (V_w - V_v)/v_eps`` (a crude stand-in for the tyre relaxation
  length, which is what really regularises a tyre at standstill).
* Road load (eq. 17): ``F_r = F_ad + F_ro + F_pr + F_sf``
  ``F_ad = 0.5 rho Cd A_f V|V|`` (aerodynamic), ``F_ro = C_rr M g cos(alpha) tanh(V/v_roll)``
  (rolling; tanh is a smooth sign so a vehicle at rest does not chatter), ``F_pr = M g sin(alpha)``
  (profile/grade force, alpha = atan(grade_percent/100), uphill positive) and ``F_sf = k_sf V``
  (Stokes/viscous friction). Power eq. 18: ``P_v = V_v F_r``.
  The rolling sign uses its own small speed ``v_roll`` (0.01 m/s), not the slip guard ``v_eps``:
  with tanh(V/0.5) a free-rolling vehicle on a 1 % grade would roll back at a steady 0.4 m/s,
  because the smoothed rolling resistance cannot hold it; with v_roll = 0.01 m/s it creeps at
  8 mm/s (a smooth sign cannot represent static friction exactly).
  Known artifact of a slip-based tyre: standing on a grade with the shaft locked, the vehicle
  creeps at ``|V| ~ v_eps * lambda_hold`` (about 1.3 mm/s on 5 % with the defaults).

Scaled vehicle (defaults; the paper emulates the vehicle on a bench with a 1 kW, 5 N.m motor)
------------------------------------------------------------------------------------------
A 120 kg four-wheel-drive light vehicle (utility-cart / quadricycle class), one motor per wheel:
``M_v = 120 kg, n_driven = 4, load_share = 0.25`` (30 kg and N = 294.3 N per corner),
``R_w = 0.25 m, G = 6`` -> effective radius ``r = R_w/G = 0.041667 m/rad``; ``J_w = 0.12 kg m^2``
(4-5 kg wheel, mass near the rim), ``Cd = 0.4, A_f = 0.8 m^2, rho = 1.2, C_rr = 0.015,
k_sf = 1.0 N s/m``, flat road. Budget for the scenario (motor speed ramps <= 40 rad/s^2, up to
140 rad/s):

* vehicle inertia referred to one shaft: (M_v/n) r^2 = 30 * 0.041667^2 = 0.05208 kg m^2
  (15 x the motor's J = 0.0035); wheel inertia J_w/G^2 = 0.12/36 = 0.00333 kg m^2.
* top speed V = 140 r = 5.83 m/s (21 km/h); acceleration a = 40 r = 1.667 m/s^2.
* accelerating tyre force per corner (M_v/n) a = 50.0 N -> 50.0 r = 2.083 N.m.
* road load at 5.83 m/s: F_ad = 0.5*1.2*0.4*0.8*5.83^2 = 6.53 N, F_ro = 0.015*120*9.81 = 17.66 N,
  F_sf = 5.83 N -> F_r = 30.0 N, per corner 7.51 N -> 0.313 N.m (44 W per motor at 140 rad/s).
* peak load torque at the end of the 0 -> 140 rad/s ramp: T_L = 2.083 + 0.313 = 2.40 N.m (< 4);
  the motor also accelerates J + J_w/G^2 = 0.00683 kg m^2: + 0.27 N.m -> T_e ~ 2.7 N.m (< 5 N.m).
  Braking 140 -> 80 rad/s at 40 rad/s^2: T_L ~ -2.08 + 0.31 = -1.77 N.m (regenerative).
* tyre use: mu = 57.5/294.3 = 0.195 at the peak -> slip ~ 1.1 %, far below the Magic-Formula peak
  (lambda ~ 0.18 for B=10, C=1.9, E=0.97): no wheel spin in the scenario.

Numerics
--------
Slip stiffness: d(dV_v/dt)/dV_v ~ -n N B C D/(M_v max(|V|, v_eps))
= -(n load_share) g cos(alpha) B C D / max(|V|, v_eps) = -186/max(|V|, v_eps) 1/s, i.e.
-373 1/s at standstill with v_eps = 0.5 m/s and -18600 1/s if v_eps = 0.01 m/s. It does not
depend on the mass (N scales with M_v).
``step`` therefore advances V_v with ``n_sub`` (default 1) exponential-Euler sub-steps

    V <- V + f(V) (1 - exp(-h c)) / c,
    c = (n N / M_v) mu(lambda) / (lambda den) + F_r'(V) / M_v >= 0,

where den = max(|V_w|, |V|, v_eps) (exact for dV/dt = f frozen-linearised with stiffness c).
The tyre term uses its chord stiffness mu/lambda, which is >= 0 everywhere (the tyre force always
pulls V_v towards V_w, also beyond the Magic-Formula peak where the tangent is negative); the
road-load terms use their tangent F_r' >= 0 (every term of eq. 17 is non-decreasing in V). For
the tyre alone the step is V_w - V <- (V_w - V) exp(-h c): it never overshoots V_w and is stable
for any h (tested at Ts = 500 us with v_eps = 0.01 m/s, h c = 9.3, where explicit Euler
oscillates and diverges). At small slip the chord equals the Jacobian B C D. With the wheel
speed held over Ts (ZOH, the only information available), a wheel ramp of acceleration a is
followed with the exact ZOH lag a/c + a Ts/2 (backward Euler would add a Ts instead of a Ts/2).

Cross-process coupling (for whoever integrates the shaft): T_L is held over [t_k, t_k + Ts]
while the shaft moves, which is an explicit coupling with per-sample loop gain
``coupling_gain = Ts (dT_L/domega) / J_total``, ``dT_L/domega = r^2 N B C D / max(|V|, v_eps)``;
stable if < 2, monotone if < 1. With the defaults (J_total = 0.00683, v_eps = 0.5 m/s) the
standstill worst case is 0.28 / 0.57 / 1.42 for Ts = 100 / 200 / 500 us, so v_eps = 0.5 m/s is
chosen to keep the coupled loop stable up to Ts = 500 us. A plant can make the coupling
semi-implicit by applying ``T_L + dTL_domega (omega - omega_k)`` inside its sub-steps.
"""
from __future__ import annotations

import math

import numpy as np

from imftc_common.vehicle_params import VehicleParams
from imftc_ev import ev_kernel as K

__all__ = ['Vehicle', 'magic_formula', 'magic_formula_slope',
           'slip_ratio', 'road_load', 'coupling_gain']


def magic_formula(lam: float, B: float = 10.0, C: float = 1.9, D: float = 1.0,
                  E: float = 0.97) -> float:
    """Pacejka Magic Formula mu(lambda) = D sin(C atan(B lam - E (B lam - atan(B lam)))).

    The paper (eq. 15, ref. [21]) uses the Magic Formula for mu(lambda) without writing it.
    """
    x = B * lam
    return D * math.sin(C * math.atan(x - E * (x - math.atan(x))))


def magic_formula_slope(lam: float, B: float = 10.0, C: float = 1.9, D: float = 1.0,
                        E: float = 0.97) -> float:
    """d mu/d lambda of :func:`magic_formula` (analytic; = B C D at lambda = 0). Not in paper."""
    x = B * lam
    phi = x - E * (x - math.atan(x))
    dphi = B * (1.0 - E) + E * B / (1.0 + x * x)
    return D * math.cos(C * math.atan(phi)) * C / (1.0 + phi * phi) * dphi


def slip_ratio(V_w: float, V_v: float, v_eps: float) -> float:
    """Guarded slip ratio (V_w - V_v)/max(|V_w|, |V_v|, v_eps). Paper eq. 16 with a guard."""
    den = max(abs(V_w), abs(V_v), v_eps)
    return (V_w - V_v) / den


def road_load(params: VehicleParams, V_v: float):
    """Road-load components (F_ad, F_ro, F_pr, F_sf) in N for the whole vehicle. Paper eq. 17."""
    a = params.grade_rad
    Mg = params.M_v * params.g
    F_ad = 0.5 * params.rho * params.Cd * params.A_f * V_v * abs(V_v)
    F_ro = params.C_rr * Mg * math.cos(a) * math.tanh(V_v / params.v_roll)
    F_pr = Mg * math.sin(a)
    F_sf = params.k_sf * V_v
    return F_ad, F_ro, F_pr, F_sf


def coupling_gain(params: VehicleParams, J_total: float, Ts: float, V: float = 0.0) -> float:
    """Per-sample gain Ts (dT_L/domega)/J_total of the explicit (ZOH) shaft-tyre coupling.

    dT_L/domega = (R_w/G)^2 N B C D / max(|V|, v_eps) at small slip; the held-torque coupling
    between the shaft integrator and this model is stable if the gain is < 2 and free of
    sample-rate oscillation if < 1 (worst case at standstill, V = 0). Not in the paper.
    """
    r = params.R_w / params.G
    K = r * r * params.normal_load * params.B * params.C * params.D / max(abs(V), params.v_eps)
    return Ts * K / J_total


class Vehicle:
    """Stateful vehicle load for one motor (paper eq. 12-18; structure in the module docstring).

    ``step(omega, Ts)`` evaluates the tyre force with the state at t_k (shaft speed omega at t_k,
    vehicle speed V_v(t_k)), returns T_L for [t_k, t_k + Ts] and then advances V_v to t_k + Ts
    with the wheel speed held (zero-order hold, like T_L on the plant side).

    After ``step``: ``V_v`` is the advanced state V_v(t_k + Ts); every other output (``V_w``,
    ``omega_w``, ``slip``, ``mu``, ``F_L``, ``F_r``, ``F_ad``, ``F_ro``, ``F_pr``, ``F_sf``,
    ``P_v``, ``T_L``, ``dTL_domega``, ``V_v_k``) belongs to the sample instant t_k that produced
    the returned T_L. ``F_L`` is per driven wheel; ``F_r`` and its parts and ``P_v = V_v F_r``
    (eq. 18) are for the whole vehicle.
    """

    __slots__ = ('params', 'n_sub', 'vh', '_V0')

    def __init__(self, params: VehicleParams, n_sub: int = 1, V0: float = 0.0):
        params.validate()
        if isinstance(n_sub, bool) or not isinstance(n_sub, int) or n_sub < 1:
            raise ValueError(f'vehicle.n_sub: must be an integer >= 1, got {n_sub!r}')
        if not math.isfinite(V0):
            raise ValueError(f'vehicle.V0: must be finite, got {V0!r}')
        self.params = params
        self.n_sub = n_sub
        a = params.grade_rad
        Mg = params.M_v * params.g
        vc = self.vh = np.zeros(K.VH_LEN)   # the kernel's constants (V_*) and state (S_*)
        vc[K.V_INV_G] = 1.0 / params.G
        vc[K.V_R_W] = params.R_w
        vc[K.V_R] = params.R_w / params.G
        vc[K.V_N] = params.normal_load
        vc[K.V_NN] = params.n_driven * vc[K.V_N]
        vc[K.V_INV_M] = 1.0 / params.M_v
        vc[K.V_C_AD] = 0.5 * params.rho * params.Cd * params.A_f
        vc[K.V_F_RO0] = params.C_rr * Mg * math.cos(a)
        vc[K.V_K_SF] = params.k_sf
        vc[K.V_V_EPS] = params.v_eps
        vc[K.V_V_ROLL] = params.v_roll
        vc[K.V_B], vc[K.V_C], vc[K.V_D], vc[K.V_E] = params.B, params.C, params.D, params.E
        vc[K.V_N_SUB] = n_sub
        vc[K.V_VEHICLE] = 1.0
        vc[K.S_F_PR] = Mg * math.sin(a)
        self._V0 = float(V0)
        self.reset()

    def reset(self, V0: float | None = None) -> None:
        """Back to the initial speed (or V0); outputs evaluated at omega = G V_v/R_w (no slip)."""
        if V0 is not None:
            self._V0 = float(V0)
        self.vh[K.S_V_V] = self._V0
        self._evaluate(self._V0 / self.vh[K.V_R])

    def _evaluate(self, omega: float) -> None:
        """Outputs at the current state without advancing (used by reset)."""
        vs = vc = self.vh
        p = self.params
        B, C, D, E = p.B, p.C, p.D, p.E
        V = float(vs[K.S_V_V])
        vs[K.S_V_V_K] = V
        omega_w = omega * vc[K.V_INV_G]
        vs[K.S_OMEGA_W] = omega_w
        V_w = vc[K.V_R_W] * omega_w
        vs[K.S_V_W] = V_w
        slip = slip_ratio(V_w, V, p.v_eps)
        vs[K.S_SLIP] = slip
        mu = magic_formula(slip, B, C, D, E)
        vs[K.S_MU] = mu
        vs[K.S_F_L] = mu * vc[K.V_N]
        vs[K.S_T_L] = vs[K.S_F_L] * vc[K.V_R]
        vs[K.S_F_AD] = vc[K.V_C_AD] * V * abs(V)
        vs[K.S_F_RO] = vc[K.V_F_RO0] * math.tanh(V / p.v_roll)
        vs[K.S_F_SF] = p.k_sf * V
        vs[K.S_F_R] = vs[K.S_F_AD] + vs[K.S_F_RO] + vs[K.S_F_PR] + vs[K.S_F_SF]
        vs[K.S_P_V] = V * vs[K.S_F_R]
        den = max(abs(V_w), abs(V), p.v_eps)
        r = vc[K.V_R]
        vs[K.S_DTL] = r * r * vc[K.V_N] * magic_formula_slope(slip, B, C, D, E) / den

    def step(self, omega: float, Ts: float) -> float:
        """Return T_L = F_L R_w / G (N.m) for [t_k, t_k+Ts] and advance V_v by Ts.

        Paper eq. 13-17 (tyre force eq. 15-16 at t_k, vehicle eq. 13 integrated with
        exponential-Euler sub-steps, see module docstring); T_L is the tyre-force reaction at the
        motor shaft (eq. 12 referred through the gear). Compiled: :func:`.ev_kernel.vehicle_step`.
        """
        return K.vehicle_step(self.vh, omega, Ts)


def _output(i: int, doc: str):
    return property(lambda self: float(self.vh[i]), doc=doc)


for _name, _i, _doc in (
        ('V_v', K.S_V_V, 'vehicle speed (m/s): V_v(t_k + Ts) after step()'),
        ('V_v_k', K.S_V_V_K, 'vehicle speed at the t_k of the last step (m/s)'),
        ('V_w', K.S_V_W, 'wheel peripheral speed R_w omega_w (m/s), eq. 14'),
        ('omega_w', K.S_OMEGA_W, 'wheel speed omega/G (rad/s)'),
        ('slip', K.S_SLIP, 'guarded slip ratio lambda, eq. 16'),
        ('mu', K.S_MU, 'tyre friction coefficient mu(lambda), eq. 15'),
        ('F_L', K.S_F_L, 'tyre force per driven wheel (N), eq. 15'),
        ('F_r', K.S_F_R, 'road load of the whole vehicle (N), eq. 17'),
        ('F_ad', K.S_F_AD, 'aerodynamic force (N), eq. 17'),
        ('F_ro', K.S_F_RO, 'rolling resistance (N), eq. 17'),
        ('F_pr', K.S_F_PR, 'grade (profile) force (N), eq. 17'),
        ('F_sf', K.S_F_SF, 'viscous (Stokes) friction (N), eq. 17'),
        ('P_v', K.S_P_V, 'road-load power V_v F_r (W), eq. 18'),
        ('T_L', K.S_T_L, 'load torque at the shaft F_L R_w / G (N.m)'),
        ('dTL_domega', K.S_DTL, 'd T_L / d omega (N.m s/rad)')):
    setattr(Vehicle, _name, _output(_i, _doc))
del _name, _i, _doc
