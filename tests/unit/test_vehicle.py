"""Vehicle load (paper eq. 12-18) and driver references (eq. 29-30): physics and numerics."""
import dataclasses
import math

import pytest

from imftc_common.scenario import build

from imftc_ev.driver import DEFAULT_POINTS, Driver, ReferenceParams
from imftc_common.vehicle_params import VehicleParams, shaft_inertia
from imftc_ev.vehicle import Vehicle, coupling_gain, magic_formula, magic_formula_slope, slip_ratio

J_MOTOR = 0.0035  # motor inertia (imftc_plant MotorParams default, paper Table 2)


def _bisect(f, lo, hi, tol=1e-14, it=200):
    """Root of f on [lo, hi] (sign change assumed); independent of the module under test."""
    flo = f(lo)
    for _ in range(it):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
        if hi - lo < tol:
            break
    return 0.5 * (lo + hi)


def _mu_ref(lam, B=10.0, C=1.9, D=1.0, E=0.97):
    """Magic Formula written out independently (Pacejka & Bakker 1992)."""
    phi = B * lam - E * (B * lam - math.atan(B * lam))
    return D * math.sin(C * math.atan(phi))


def _road_load_ref(p, V):
    """Eq. 17 written out independently of the module."""
    a = math.atan(p.grade_percent / 100.0)
    return (0.5 * p.rho * p.Cd * p.A_f * V * abs(V)
            + p.C_rr * p.M_v * p.g * math.cos(a) * math.tanh(V / p.v_roll)
            + p.M_v * p.g * math.sin(a) + p.k_sf * V)


# --------------------------------------------------------------------------- parameters

def test_default_params_validate_and_bad_values_name_the_key():
    VehicleParams().validate()
    ReferenceParams().validate()
    bad = {'M_v': 0.0, 'R_w': -1.0, 'G': float('nan'), 'C': 2.5, 'E': 1.2, 'D': -0.1,
           'v_eps': 0.0, 'grade_percent': 150.0, 'n_driven': 0, 'load_share': 0.5,
           'k_sf': -1.0, 'J_w': -0.1}
    for key, val in bad.items():
        with pytest.raises(ValueError, match=rf'^vehicle\.{key}:'):
            dataclasses.replace(VehicleParams(), **{key: val}).validate()
    # built from config through the one schema mechanism (imftc_common.scenario.build)
    with pytest.raises(ValueError, match=r'^vehicle\.foo: unknown'):
        build(VehicleParams, {'foo': 1.0}, 'vehicle')
    assert build(VehicleParams, {'M_v': 80.0}, 'vehicle').M_v == 80.0
    for kw in ({'points': ((0.0, 0.0), (0.0, 1.0))}, {'points': ()},
               {'points': ((0.0, float('inf')),)}, {'points': 'abc'}):
        with pytest.raises(ValueError, match=r'^driver\.points:'):
            ReferenceParams(**kw).validate()
    for key, val in (('phi_ref', 0.0), ('flux_rise_time', -0.1), ('smoothing', float('nan'))):
        with pytest.raises(ValueError, match=rf'^driver\.{key}:'):
            dataclasses.replace(ReferenceParams(), **{key: val}).validate()
    with pytest.raises(ValueError, match=r'^driver\.bar: unknown'):
        build(ReferenceParams, {'bar': 1}, 'driver')
    # YAML gives lists of lists: normalised to a tuple of float pairs
    rp = build(ReferenceParams, {'points': [[0, 0], [1, 50]]}, 'driver')
    assert rp.points == ((0.0, 0.0), (1.0, 50.0))


def test_shaft_inertia_and_normal_load():
    p = VehicleParams()
    assert shaft_inertia(p) == pytest.approx(p.J_w / p.G ** 2, rel=1e-15)
    p5 = dataclasses.replace(p, grade_percent=5.0)
    assert p5.normal_load == pytest.approx(0.25 * 120 * 9.81 / math.sqrt(1 + 0.05 ** 2), rel=1e-12)


# --------------------------------------------------------------------------- tyre

def test_magic_formula_peak_location_and_value():
    B, C, D, E = 10.0, 1.9, 1.0, 0.97
    # numerical peak: dense scan then golden-section refinement
    grid = [i * 1e-4 for i in range(1, 10001)]
    lam0 = max(grid, key=lambda l: magic_formula(l, B, C, D, E))
    a, b = lam0 - 2e-4, lam0 + 2e-4
    gr = (math.sqrt(5) - 1) / 2
    for _ in range(100):
        c, d = b - gr * (b - a), a + gr * (b - a)
        if magic_formula(c, B, C, D, E) > magic_formula(d, B, C, D, E):
            b = d
        else:
            a = c
    lam_pk = 0.5 * (a + b)
    mu_pk = magic_formula(lam_pk, B, C, D, E)
    # the peak of D sin(C atan(phi)) is D exactly (C > 1 lets C atan(phi) reach pi/2)
    assert mu_pk == pytest.approx(D, abs=1e-12)
    # analytic location: phi(lam) = tan(pi/(2C)); solved by bisection (independent path)
    target = math.tan(math.pi / (2 * C))
    lam_an = _bisect(lambda l: B * l - E * (B * l - math.atan(B * l)) - target, 1e-6, 1.0)
    # the top is flat (mu'' finite), so golden section locates it to ~sqrt(eps) ~ 1e-7
    assert lam_pk == pytest.approx(lam_an, abs=1e-6)
    # dry asphalt: peak near 15-20 % slip (Pacejka data for B=10, C=1.9, E=0.97: 0.18)
    assert 0.15 < lam_pk < 0.21
    # beyond the peak it falls towards D sin(C pi/2) (wheel spin) and it is odd (braking)
    # (E = 0.97 makes the approach slow: phi ~ 0.03 B lambda, so probe lambda = 1e5)
    assert magic_formula(1.0) < 0.95 and magic_formula(1e5) == pytest.approx(
        math.sin(C * math.pi / 2), abs=1e-4)
    for lam in (0.01, 0.1, 0.5):
        assert magic_formula(-lam) == -magic_formula(lam)
        assert magic_formula(lam) == pytest.approx(_mu_ref(lam), rel=1e-14)


def test_magic_formula_slope_matches_finite_difference():
    h = 1e-7
    for lam in (-0.6, -0.1, 0.0, 0.003, 0.05, 0.18, 0.4, 1.2):
        fd = (magic_formula(lam + h) - magic_formula(lam - h)) / (2 * h)
        # central FD error ~ h^2 mu'''/6 + eps/h ~ 1e-9 for |mu'''| < 1e4
        assert magic_formula_slope(lam) == pytest.approx(fd, abs=1e-6)
    assert magic_formula_slope(0.0) == pytest.approx(10 * 1.9 * 1.0, rel=1e-14)  # B C D


def test_slip_guard():
    assert slip_ratio(0.0, 0.0, 0.5) == 0.0
    assert slip_ratio(2.0, 1.0, 0.5) == pytest.approx(0.5)           # traction: / V_w
    assert slip_ratio(1.0, 2.0, 0.5) == pytest.approx(-0.5)          # braking: / V_v
    assert slip_ratio(0.1, 0.0, 0.5) == pytest.approx(0.2)           # standstill: / v_eps
    assert slip_ratio(0.0, 3.0, 0.5) == pytest.approx(-1.0)          # locked wheel


# --------------------------------------------------------------------------- vehicle

def test_step_uses_state_at_start_of_period():
    p = VehicleParams()
    v = Vehicle(p, V0=3.0)
    omega = 75.0
    T_L = v.step(omega, 1e-4)
    V_w = omega / p.G * p.R_w
    lam = slip_ratio(V_w, 3.0, p.v_eps)
    assert v.V_v_k == 3.0 and v.V_v != 3.0
    assert v.slip == pytest.approx(lam, rel=1e-14)
    assert T_L == v.T_L == pytest.approx(_mu_ref(lam) * p.normal_load * p.R_w / p.G, rel=1e-12)
    assert v.F_r == pytest.approx(_road_load_ref(p, 3.0), rel=1e-12)
    assert v.P_v == pytest.approx(3.0 * v.F_r, rel=1e-15)                      # eq. 18
    assert v.F_r == pytest.approx(v.F_ad + v.F_ro + v.F_pr + v.F_sf, rel=1e-15)  # eq. 17
    assert v.omega_w == pytest.approx(omega / p.G) and v.V_w == pytest.approx(V_w)


def test_dTL_domega_matches_finite_difference():
    p = VehicleParams()
    for V0, omega in ((0.0, 3.0), (3.0, 75.0), (3.0, 60.0), (0.2, 1.0)):
        d = 1e-6
        a, b, c = Vehicle(p, V0=V0), Vehicle(p, V0=V0), Vehicle(p, V0=V0)
        T1 = a.step(omega + d, 1e-4)
        T0 = b.step(omega - d, 1e-4)
        c.step(omega, 1e-4)
        assert c.dTL_domega == pytest.approx((T1 - T0) / (2 * d), rel=1e-5)


def _rk4_coast(p, V0, T, h):
    """Independent fine-step RK4 of M dV/dt = -F_r(V) (eq. 13 with F_L = 0)."""
    f = lambda V: -_road_load_ref(p, V) / p.M_v
    V, out = V0, [V0]
    for _ in range(int(round(T / h))):
        k1 = f(V)
        k2 = f(V + 0.5 * h * k1)
        k3 = f(V + 0.5 * h * k2)
        k4 = f(V + h * k3)
        V += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(V)
    return out


def test_coast_down_stokes_only_matches_exponential():
    # D = 0: frictionless road, F_L = 0 whatever the shaft does; only F_sf = k_sf V acts
    p = dataclasses.replace(VehicleParams(), D=0.0, Cd=0.0, C_rr=0.0, k_sf=10.0)
    v = Vehicle(p, V0=5.0)
    Ts, T = 2e-4, 10.0
    for k in range(int(round(T / Ts))):
        assert v.step(0.0, Ts) == 0.0
    exact = 5.0 * math.exp(-p.k_sf / p.M_v * T)
    # backward-Euler global error ~ T a^2 h / 2 = 10 (1/12)^2 2e-4 / 2 = 7e-6 (relative)
    assert v.V_v == pytest.approx(exact, rel=2e-5)


def test_coast_down_aero_and_grade_matches_analytic():
    # M dV/dt = -(c V^2 + F_pr): V = sqrt(F/c) tan(atan(V0 sqrt(c/F)) - sqrt(c F) t / M)
    p = dataclasses.replace(VehicleParams(), D=0.0, C_rr=0.0, k_sf=0.0, grade_percent=3.0)
    c = 0.5 * p.rho * p.Cd * p.A_f
    F = p.M_v * p.g * math.sin(math.atan(0.03))
    V0, Ts = 6.0, 2e-4
    v = Vehicle(p, V0=V0)
    worst = 0.0
    for k in range(1, int(round(15.0 / Ts)) + 1):
        v.step(0.0, Ts)
        t = k * Ts
        exact = math.sqrt(F / c) * math.tan(math.atan(V0 * math.sqrt(c / F))
                                            - math.sqrt(c * F) * t / p.M_v)
        worst = max(worst, abs(v.V_v - exact))
    assert exact > 0.5      # still rolling uphill at 15 s (stops at ~19 s)
    # first-order error ~ (h/2) |dV/dt|_max t = 1e-4 * 0.6 * 15 ~ 1e-3 bound; typical far less
    assert worst < 2e-4


def test_coast_down_full_road_load_matches_fine_rk4():
    p = dataclasses.replace(VehicleParams(), D=0.0, grade_percent=3.0)
    V0, Ts, T = 6.0, 2e-4, 20.0
    ref = _rk4_coast(p, V0, T, 1e-4)    # h = 1e-4: RK4 error < 1e-12 here
    v = Vehicle(p, V0=V0)
    worst = 0.0
    for k in range(1, int(round(T / Ts)) + 1):
        v.step(0.0, Ts)
        worst = max(worst, abs(v.V_v - ref[2 * k]))
        assert math.isfinite(v.V_v)
    # 3 % grade (35 N) > rolling (17.6 N): it stops after ~10 s and rolls back, so the smooth
    # rolling-sign region (|V| < v_roll) is crossed and must be integrated without chatter
    assert ref[-1] < -0.5
    # linearly implicit Euler, h = 2e-4: error ~ h/2 |V''| T ~ 1e-4 * 0.05 * 20 = 1e-4
    assert worst < 1e-4


def test_steady_state_small_slip_force_balance():
    p = VehicleParams()
    omega = 120.0
    V_w = omega / p.G * p.R_w
    v = Vehicle(p, V0=V_w)
    for _ in range(30000):        # 3 s >> slip time constant V/(g B C D) ~ 27 ms
        v.step(omega, 1e-4)
    assert v.V_v == pytest.approx(v.V_v_k, abs=1e-12)          # settled
    assert p.n_driven * v.F_L == pytest.approx(v.F_r, rel=1e-9)  # eq. 13 at rest
    mu_needed = v.F_r / (p.n_driven * p.normal_load)
    lam_needed = _bisect(lambda l: _mu_ref(l) - mu_needed, 0.0, 0.18)
    assert v.slip == pytest.approx(lam_needed, rel=1e-7)
    assert 0.0 < v.slip < 5e-3                                  # ~0.13 %: small traction slip
    assert v.V_v == pytest.approx(V_w * (1 - v.slip), rel=1e-12)
    assert v.T_L == pytest.approx(v.F_L * p.R_w / p.G, rel=1e-15)
    assert v.P_v == pytest.approx(v.V_v * v.F_r, rel=1e-9)


def test_standstill_no_nan_zero_force():
    p = VehicleParams()
    v = Vehicle(p)
    for _ in range(1000):
        T_L = v.step(0.0, 2e-4)
    for name in ('V_v', 'V_w', 'omega_w', 'slip', 'mu', 'F_L', 'F_r', 'F_ad', 'F_ro', 'F_pr',
                 'F_sf', 'P_v', 'T_L'):
        assert getattr(v, name) == 0.0, name         # exactly: every term is odd in V
    assert T_L == 0.0 and math.isfinite(v.dTL_domega)
    # launch with a shaft-speed step from rest: bounded, finite, no wheel-spin blow-up
    for _ in range(5000):
        v.step(50.0, 2e-4)
        assert math.isfinite(v.V_v) and abs(v.T_L) <= p.D * p.normal_load * p.R_w / p.G + 1e-12
    v.reset()
    assert v.V_v == 0.0 and v.T_L == 0.0


def test_standstill_on_grade_locked_shaft_holds():
    p = dataclasses.replace(VehicleParams(), grade_percent=5.0)
    v = Vehicle(p)
    for _ in range(25000):   # 5 s
        v.step(0.0, 2e-4)
    # tyre creep artefact of a slip model: |V| ~ v_eps * F_pr/(n N BCD) = 0.5*0.05/19 = 1.3 mm/s
    assert -3e-3 < v.V_v < 0.0
    assert v.V_v == pytest.approx(v.V_v_k, abs=1e-12)                 # settled
    assert p.n_driven * v.F_L == pytest.approx(v.F_r, rel=1e-9)       # force balance, eq. 13
    F_pr = p.M_v * p.g * math.sin(math.atan(0.05))
    # rolling resistance opposes the creep (tanh(-1.3e-3/0.01) ~ -0.13 of 17.6 N = -2.3 N):
    # the tyre holds F_pr + F_ro ~ 0.96 F_pr
    assert 0.9 * F_pr < p.n_driven * v.F_L < F_pr
    assert v.T_L == pytest.approx(v.F_r / p.n_driven * p.R_w / p.G, rel=1e-9)
    assert v.T_L > 0.0   # the motor must push forward to hold the car


def _lambda_peak(p):
    target = math.tan(math.pi / (2 * p.C))
    return _bisect(lambda l: p.B * l - p.E * (p.B * l - math.atan(p.B * l)) - target, 1e-6, 1.0)


def test_scaled_vehicle_load_torque_within_rating_on_ramp():
    p = VehicleParams()
    v = Vehicle(p)
    Ts = 1e-4
    T_max, lam_max = -1e9, 0.0
    for k in range(int(round(6.0 / Ts))):
        omega = min(40.0 * k * Ts, 140.0)          # shaft follows the 40 rad/s^2 ramp exactly
        T_max = max(T_max, v.step(omega, Ts))
        lam_max = max(lam_max, abs(v.slip))
    assert T_max < 5.0                              # the motor rating
    # docstring estimate: (M/n)(40 r) r + F_r(5.83 m/s)/n r = 2.083 + 0.313 = 2.40 N.m
    r = p.R_w / p.G
    est = p.M_v / p.n_driven * 40.0 * r * r + _road_load_ref(p, 140 * r) / p.n_driven * r
    assert T_max == pytest.approx(est, rel=0.02)    # slip lag lowers V slightly: < 2 %
    # and with the shaft-side inertia (motor + wheel) the motor torque stays < 5 N.m
    assert T_max + (J_MOTOR + shaft_inertia(p)) * 40.0 < 4.0
    assert lam_max < 0.1 * _lambda_peak(p)          # no wheel spin: slip ~1 % vs 18 % peak
    # after the ramp: cruising at 140 rad/s only the road load remains
    assert v.T_L == pytest.approx(_road_load_ref(p, v.V_v) / p.n_driven * r, rel=1e-3)


def test_default_driver_scenario_within_rating():
    p = VehicleParams()
    v = Vehicle(p)
    d = Driver(ReferenceParams())
    Ts = 1e-4
    T_e_max = 0.0
    for k in range(int(round(20.0 / Ts))):
        w, dw, _, _, _, _ = d.reference(k * Ts)
        T_L = v.step(w, Ts)
        T_e_max = max(T_e_max, abs(T_L + (J_MOTOR + shaft_inertia(p)) * dw))
    assert T_e_max < 4.0


def test_stability_ts_500us_stiff_slip():
    # v_eps = 0.01 m/s: slip stiffness g B C D / v_eps = 18600 1/s; h lambda = 9.3 at Ts = 500 us,
    # far outside explicit Euler's stability (2). The exponential step must converge monotonically.
    p = dataclasses.replace(VehicleParams(), v_eps=0.01)
    Ts = 5e-4
    omega = 0.2                                   # V_w = 8.3 mm/s < v_eps: stiffest regime
    V_w = omega / p.G * p.R_w
    nN = p.n_driven * p.normal_load

    def f(V):
        return (nN * _mu_ref(slip_ratio(V_w, V, p.v_eps)) - _road_load_ref(p, V)) / p.M_v

    V_eq = _bisect(f, -0.01, V_w)
    v = Vehicle(p)
    prev = v.V_v
    for _ in range(200):
        v.step(omega, Ts)
        assert prev - 1e-15 <= v.V_v <= V_eq + 1e-12          # monotone, no overshoot
        prev = v.V_v
    assert v.V_v == pytest.approx(V_eq, abs=1e-9)
    # explicit Euler at the same Ts diverges into oscillation: the test does exercise stiffness
    V, osc = 0.0, 0
    for _ in range(50):
        V_new = V + Ts * f(V)
        osc += (V_new - V_eq) * (V - V_eq) < 0
        V = V_new
    assert osc > 10 and abs(V - V_eq) > 1e-4


def test_stability_ts_500us_scenario_matches_fine_step():
    # the whole driver scenario with Ts = 500 us stays close to a 50 us run
    p = VehicleParams()
    d = Driver(ReferenceParams())
    Tc_s, Tf_s = 5e-4, 5e-5
    coarse, fine = Vehicle(p), Vehicle(p)
    err_V = err_T = 0.0
    for k in range(int(round(20.0 / Tc_s))):
        t = k * Tc_s
        Tc = coarse.step(d.speed(t)[0], Tc_s)
        for j in range(10):
            Tf = fine.step(d.speed(t + j * Tf_s)[0], Tf_s)
            if j == 0:
                err_T = max(err_T, abs(Tc - Tf))
        err_V = max(err_V, abs(coarse.V_v - fine.V_v))
        assert math.isfinite(coarse.V_v)
    # What remains is the ZOH of the wheel speed: V_v lags by an extra a (Ts_c - Ts_f)/2 =
    # 1.667 * 2.25e-4 = 3.75e-4 m/s; the worst place is low speed (den = v_eps) where this
    # shifts the slip by 3.75e-4/v_eps and T_L by r N B C D * that = 0.175 N.m. 20 % margin.
    a = 40.0 * p.R_w / p.G
    lag = a * (Tc_s - Tf_s) / 2
    assert err_V < 1.2 * lag
    dT = (p.R_w / p.G) * p.normal_load * p.B * p.C * p.D * lag / p.v_eps
    assert err_T < 1.2 * dT


def test_coupling_gain_predicts_shaft_loop_stability():
    # Rigid shaft (J + J_w/G^2) domega/dt = -T_L with T_L held over Ts (what the plant does),
    # launched with a speed difference between wheel and vehicle in the standstill regime.
    def run(p, Ts, steps=400):
        v = Vehicle(p)
        J = J_MOTOR + shaft_inertia(p)
        omega = 2.0                                    # V_w = 0.083 m/s < v_eps
        hist = []
        for _ in range(steps):
            T_L = v.step(omega, Ts)
            omega += Ts * (-T_L) / J
            hist.append(T_L)
        # sample-rate alternation over the last 50 samples: second difference (a smooth trend,
        # here the slow coast-down under rolling resistance, gives ~1e-7 N.m)
        return max(abs(hist[i + 1] - 2 * hist[i] + hist[i - 1]) for i in range(-50, -1))

    p = VehicleParams()
    J = J_MOTOR + shaft_inertia(p)
    g = coupling_gain(p, J, 5e-4)
    assert 1.0 < g < 2.0                               # default v_eps = 0.5 m/s: stable at 500 us
    assert run(p, 5e-4) < 1e-6                         # transient (factor 1-g = -0.42) died out
    assert coupling_gain(p, J, 2e-4) < 1.0             # and monotone for Ts <= 200 us
    p_bad = dataclasses.replace(p, v_eps=0.15)
    assert coupling_gain(p_bad, J, 5e-4) > 2.0
    assert run(p_bad, 5e-4) > 1.0                      # limit cycle: T_L flips +-12 N.m


def test_deterministic_and_reset():
    p = VehicleParams()
    a, b = Vehicle(p), Vehicle(p)
    d = Driver(ReferenceParams())
    out_a = [a.step(d.speed(k * 1e-3)[0], 1e-3) for k in range(5000)]
    out_b = [b.step(d.speed(k * 1e-3)[0], 1e-3) for k in range(5000)]
    assert out_a == out_b
    a.reset()
    assert [a.step(d.speed(k * 1e-3)[0], 1e-3) for k in range(5000)] == out_a


# --------------------------------------------------------------------------- driver

def _fd_check(fun, ts, h, tol0, tol1):
    for t in ts:
        y0, d0, dd0 = fun(t)
        yp, dp, _ = fun(t + h)
        ym, dm, _ = fun(t - h)
        assert d0 == pytest.approx((yp - ym) / (2 * h), abs=tol0), t
        assert dd0 == pytest.approx((dp - dm) / (2 * h), abs=tol1), t


def test_speed_reference_derivatives_match_finite_differences():
    d = Driver(ReferenceParams())
    ts = [i * 1.3e-3 for i in range(int(21.0 / 1.3e-3))]        # hits every blend densely
    # h = 1e-6: FD error of d1 ~ eps*140/h = 3e-8; of d2 ~ h |jump of d3| = 1e-6 * 6*100/0.01...
    # bounded by h * 6 |ds| / T_b^2 = 1e-6 * 2.4e4 = 0.024 rad/s^3 at blend ends (scale 600)
    _fd_check(d.speed, ts, 1e-6, 1e-5, 0.05)


def test_flux_reference_derivatives_and_ends():
    rp = ReferenceParams(phi_ref=0.8, flux_rise_time=0.3)
    d = Driver(rp)
    _fd_check(d.flux, [i * 1e-3 for i in range(-10, 400)], 1e-6, 1e-6, 1e-3)
    assert d.flux(0.0) == (0.0, 0.0, 0.0) and d.flux(-1.0) == (0.0, 0.0, 0.0)
    assert d.flux(0.3) == (0.8, 0.0, 0.0) and d.flux(5.0) == (0.8, 0.0, 0.0)
    # smooth joins at both ends: value, slope and curvature -> 0 (C2); monotone rise
    for t in (1e-8, 0.3 - 1e-8):    # dd ~ 60 phi x / T^2 -> 5e-5 at x = 3e-8
        p, dp, ddp = d.flux(t)
        assert abs(dp) < 1e-9 and abs(ddp) < 1e-4
    vals = [d.flux(i * 1e-3)[0] for i in range(301)]
    assert all(b >= a for a, b in zip(vals, vals[1:]))
    assert d.flux(0.15)[0] == pytest.approx(0.4, abs=1e-15)     # symmetric smoothstep
    assert d.flux(0.15)[1] == pytest.approx(0.8 * 1.875 / 0.3)   # peak rate 15/8 phi/T
    assert Driver(ReferenceParams(flux_rise_time=0.0)).flux(0.0) == (0.8, 0.0, 0.0)


def test_speed_reference_shape():
    Tb = 0.1
    d = Driver(ReferenceParams(smoothing=Tb))
    # at rest until the first corner (0.5 s): exactly zero with zero derivatives
    for t in (-1.0, 0.0, 0.25, 0.5):
        assert d.speed(t) == (0.0, 0.0, 0.0)
    # mid-ramp: raw profile delayed by Tb/2, exact slope, zero curvature
    w, dw, ddw = d.speed(2.0)
    assert w == pytest.approx(40.0 * (2.0 - Tb / 2 - 0.5), abs=1e-10)
    assert dw == pytest.approx(40.0, abs=1e-12) and ddw == 0.0
    # plateaus reached exactly Tb after each corner
    for t, target in ((3.0 + Tb, 100.0), (5.9, 100.0), (7.0 + Tb, 140.0), (10.5 + Tb, 80.0),
                      (20.0, 80.0), (100.0, 80.0)):
        w, dw, ddw = d.speed(t)
        assert w == pytest.approx(target, abs=1e-9) and abs(dw) < 1e-9 and ddw == 0.0
    assert d.t_settled == pytest.approx(10.5 + Tb)
    # bounds: |d1| <= raw slope, |d2| <= 1.5 |ds| / Tb (kernel peak 6x(1-x)/Tb at x = 1/2)
    ts = [i * 1e-4 for i in range(0, 210000)]
    d1 = [abs(d.speed(t)[1]) for t in ts[::7]]
    d2 = [abs(d.speed(t)[2]) for t in ts[::7]]
    assert max(d1) <= 40.0 + 1e-9
    # every corner of the default profile changes the slope by 40 rad/s^2 (plateaus between)
    assert max(d2) <= 1.5 * 40.0 / Tb + 1e-9
    assert max(d2) == pytest.approx(1.5 * 40.0 / Tb, rel=1e-3)
    # C2: curvature continuous across a blend end (left/right limits)
    for tc in (0.5, 3.0, 6.0, 7.0, 9.0, 10.5):
        for te in (tc, tc + Tb):
            assert abs(d.speed(te - 1e-9)[2] - d.speed(te + 1e-9)[2]) < 1e-4


def test_speed_reference_raw_when_unsmoothed_and_pure():
    pts = ((1.0, 10.0), (2.0, 30.0), (2.5, 30.0), (3.0, 0.0))
    d = Driver(ReferenceParams(points=pts, smoothing=0.0))
    assert d.speed(0.0) == (10.0, 0.0, 0.0)
    assert d.speed(1.5)[0] == pytest.approx(20.0) and d.speed(1.5)[1] == pytest.approx(20.0)
    assert d.speed(2.75)[0] == pytest.approx(15.0) and d.speed(2.75)[1] == pytest.approx(-60.0)
    assert d.speed(4.0) == (pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12), 0.0)
    # overlapping blends (segments shorter than Tb) are still C2 and FD-consistent
    d2 = Driver(ReferenceParams(points=pts, smoothing=0.8))
    _fd_check(d2.speed, [i * 1e-3 for i in range(500, 4500)], 1e-6, 1e-5, 1e-3)
    # pure function of t: order of calls does not matter
    d3 = Driver(ReferenceParams())
    ts = [0.3, 7.05, 2.0, 10.52, 0.3]
    first = [d3.reference(t) for t in ts]
    assert [d3.reference(t) for t in reversed(ts)] == list(reversed(first))
    assert ReferenceParams().points == DEFAULT_POINTS
