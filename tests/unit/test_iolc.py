"""Unit tests of the input-output linearization controller (imftc_control.iolc, paper section 3).

Closed loops run the controller on the TRUE plant state (InductionMotor, n_sub=2, RK4), with the
voltage held over Ts (zero-order hold) exactly as the drive loop does.
"""
import math

import numpy as np
import pytest

from imftc_control.iolc import IOLC, IOLCParams, lie_derivatives
from imftc_common.motor_params import MotorParams
from imftc_plant.motor import InductionMotor, derivatives

MOTOR = MotorParams()
C = MOTOR.coefficients()
PHI_N = 0.8        # Wb, flux reference of the scenario
T_RATED = 5.0      # N.m, paper Table 2


# ----------------------------------------------------------------------------- helpers
def flux_ramp(t, t_phi=0.3):
    """phi_ref: 0 -> 0.8 Wb linearly in t_phi (the scenario's start-up), then constant."""
    if t < t_phi:
        return PHI_N * t / t_phi, PHI_N / t_phi
    return PHI_N, 0.0


def make_ref(w_final=100.0, acc=200.0, t_w=0.4, step=False):
    """Flux ramp, then at t_w a speed ramp (acc rad/s^2) or a step to w_final."""
    t_end_ramp = t_w + w_final / acc

    def ref(t):
        phr, dphr = flux_ramp(t)
        if t < t_w:
            w, dw = 0.0, 0.0
        elif step:
            w, dw = w_final, 0.0
        elif t < t_end_ramp:
            w, dw = acc * (t - t_w), acc
        else:
            w, dw = w_final, 0.0
        return (w, dw, 0.0, phr, dphr, 0.0)
    return ref


def load_ramp(T, t0, dt=0.2):
    """Load torque ramped from 0 to T over [t0, t0 + dt] (unknown to the controller)."""
    def load(t):
        return T * min(1.0, max(0.0, (t - t0) / dt))
    return load


def simulate(t_end, ref, load=lambda t: 0.0, Ts=2e-4, params=None, r_factor=1.0,
             t_r_change=0.0):
    """Closed loop; returns a dict of numpy arrays sampled at t_k (state before the step)."""
    params = IOLCParams() if params is None else params
    plant = InductionMotor(MOTOR, n_sub=2)
    ctrl = IOLC(MOTOR, Ts, params)
    n = int(round(t_end / Ts))
    log = np.empty((n, 12))
    for k in range(n):
        t = k * Ts
        if r_factor != 1.0 and t >= t_r_change:
            plant.set_resistance_factors(r_factor, r_factor)
        x = plant.x
        r = ref(t)
        ua, ub = ctrl.step(x, r)
        log[k] = (t, x[0], x[1], x[2], x[3], x[4], ua, ub, ctrl.saturated, r[0], r[3],
                  ctrl.z_w)
        plant.step(ua, ub, load(t), Ts)
    t = log[:, 0]
    return dict(t=t, i=np.hypot(log[:, 1], log[:, 2]), phi=np.hypot(log[:, 3], log[:, 4]),
                w=log[:, 5], u=np.hypot(log[:, 6], log[:, 7]), sat=log[:, 8] > 0.5,
                w_ref=log[:, 9], phi_ref=log[:, 10], z_w=log[:, 11], ctrl=ctrl, plant=plant)


def steady(res, window=0.2):
    """Mean speed and flux modulus over the last `window` seconds."""
    m = res['t'] >= res['t'][-1] - window
    return float(res['w'][m].mean()), float(res['phi'][m].mean())


def rated_load_run(w_final, Ts=2e-4, params=None, r_factor=1.0, t_r_change=0.0):
    """Flux build-up, speed ramp 200 rad/s^2 from 0.4 s, 5 N.m ramped in over 1.2-1.4 s."""
    return simulate(2.4, make_ref(w_final), load_ramp(T_RATED, 1.2), Ts=Ts, params=params,
                    r_factor=r_factor, t_r_change=t_r_change)


# ----------------------------------------------------------------------------- parameters
@pytest.mark.parametrize('key,value', [('lambda_phi', 0.0), ('lambda_w', -1.0),
                                       ('Vdc', float('nan')), ('phi_min', 0.0),
                                       ('integral', 1), ('zoh_compensation', 'yes')])
def test_params_validate_names_the_key(key, value):
    with pytest.raises(ValueError, match=rf'^controller\.{key}: '):
        IOLCParams(**{key: value}).validate()


def test_bad_sample_time_rejected():
    with pytest.raises(ValueError, match=r'^controller\.Ts: '):
        IOLC(MOTOR, 0.0, IOLCParams())


def test_gains_place_a_triple_pole():
    """k2, k1, k0 are the coefficients of (s + lambda)^3 (double pole without integral)."""
    p = IOLCParams(lambda_phi=150.0, lambda_w=40.0)
    for (k2, k1, k0), lam in zip(p.gains(), (150.0, 40.0)):
        np.testing.assert_allclose([1.0, k2, k1, k0], np.poly([-lam] * 3), rtol=1e-12)
    for (k2, k1, k0), lam in zip(IOLCParams(integral=False).gains(), (150.0, 40.0)):
        np.testing.assert_allclose([1.0, k2, k1], np.poly([-lam] * 2), rtol=1e-12)
        assert k0 == 0.0


# ----------------------------------------------------------------------------- (1) Lie derivatives
def _ydot_model(x, u, T_L):
    """y1' and y2' straight from the plant model (motor.derivatives), independent of iolc.py."""
    d = derivatives(C, x[0], x[1], x[2], x[3], x[4], u[0], u[1], T_L)
    return np.array([2.0 * (x[2] * d[2] + x[3] * d[3]), d[4]])


def _xdot_model(x, u, T_L):
    return np.array(derivatives(C, x[0], x[1], x[2], x[3], x[4], u[0], u[1], T_L))


def test_lie_derivatives_match_finite_differences_of_the_model():
    """Paper eq. 24: y'' = L_f^2 h + E(x) u, checked by the chain rule y'' = (d y'/dx) x'.

    d y'/dx by central differences of y'(x) computed from motor.derivatives(). y' is a quadratic
    polynomial of x, so central differences have no truncation error; with h = 1e-6 * scale the
    round-off is ~eps |y'|/h ~ 1e-10 relative, hence the 1e-6 relative tolerance.
    """
    rng = np.random.default_rng(20240519)
    scale = np.array([10.0, 10.0, 1.0, 1.0, 150.0])   # A, A, Wb, Wb, rad/s
    for _ in range(50):
        x = rng.uniform(-1.0, 1.0, 5) * scale
        u = rng.uniform(-300.0, 300.0, 2)
        T_L = rng.uniform(-5.0, 5.0)
        # relative degree 2: y' does not depend on u
        np.testing.assert_allclose(_ydot_model(x, u, T_L), _ydot_model(x, -u, T_L), rtol=1e-14)
        J = np.empty((2, 5))
        for j in range(5):
            h = 1e-6 * scale[j]
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            J[:, j] = (_ydot_model(xp, u, T_L) - _ydot_model(xm, u, T_L)) / (2.0 * h)
        yddot_fd = J @ _xdot_model(x, u, T_L)

        y1, y2, dy1, dy2, L1, L2, E11, E12, E21, E22 = lie_derivatives(C, *x, T_L=T_L)
        E = np.array([[E11, E12], [E21, E22]])
        Lf2h = np.array([L1, L2])
        yddot_lie = Lf2h + E @ u
        ref_scale = np.abs(Lf2h) + np.abs(E) @ np.abs(u)
        assert np.all(np.abs(yddot_lie - yddot_fd) <= 1e-6 * ref_scale), (yddot_lie, yddot_fd)
        # first derivatives and outputs are exact re-writings of the model
        np.testing.assert_allclose([dy1, dy2], _ydot_model(x, u, T_L), rtol=1e-12, atol=1e-9)
        assert y1 == pytest.approx(x[2] ** 2 + x[3] ** 2, rel=1e-15) and y2 == x[4]


def test_decoupling_matrix_determinant_and_paper_forms():
    """det E = 2 a4 g^2 (k_T/J) |phi|^2 (corrected eq. 26); row 1 equals the paper's 2 a2 Lr phi."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        x = rng.uniform(-1.0, 1.0, 5) * [10.0, 10.0, 1.0, 1.0, 150.0]
        _, _, _, _, _, _, E11, E12, E21, E22 = lie_derivatives(C, *x)
        y1 = x[2] ** 2 + x[3] ** 2
        assert E11 * E22 - E12 * E21 == pytest.approx(2 * C.a4 * C.g ** 2 * C.k_T / C.J * y1,
                                                      rel=1e-12)
        # paper eq. 25 first row: 2 a2 Lr phi (a2 Lr = a4 g: consistent with our derivation)
        assert E11 == pytest.approx(2 * C.a2 * MOTOR.Lr * x[2], rel=1e-12)
        # paper eq. 25 second row with k_T = (3/2) p Lm/Lr instead of p Lm/Lr
        assert E22 == pytest.approx(C.k_T / (MOTOR.J * C.sigma * MOTOR.Ls) * x[2], rel=1e-12)


def test_load_torque_only_shifts_the_first_derivative():
    """dy2 with T_L = 0 is off by exactly T_L/J; L_f^2 h2 only by the friction term f_v T_L/J^2."""
    x = (1.2, -0.7, 0.5, 0.6, 80.0)
    a = lie_derivatives(C, *x, T_L=0.0)
    b = lie_derivatives(C, *x, T_L=T_RATED)
    assert a[3] - b[3] == pytest.approx(T_RATED / MOTOR.J, rel=1e-12)
    assert b[5] - a[5] == pytest.approx(MOTOR.f_v * T_RATED / MOTOR.J ** 2, rel=1e-9)
    assert a[4] == b[4] and a[6:] == b[6:]


def test_step_inverts_the_decoupling_matrix():
    """Unsaturated, no ZOH shift, PD only: L_f^2 h + E u equals v of eq. 29-30 (to round-off)."""
    p = IOLCParams(integral=False, zoh_compensation=False)
    ctrl = IOLC(MOTOR, 2e-4, p)
    (k2p, k1p, _), (k2w, k1w, _) = p.gains()
    x = (1.5, 0.8, 0.55, -0.52, 90.0)
    ref = (92.0, 5.0, 1.0, 0.8, 0.1, -0.2)
    ua, ub = ctrl.step(x, ref)
    assert not ctrl.saturated and not ctrl.buildup
    y1, y2, dy1, dy2, L1, L2, E11, E12, E21, E22 = lie_derivatives(C, *x)
    r1, dr1, ddr1 = ref[3] ** 2, 2 * ref[3] * ref[4], 2 * (ref[4] ** 2 + ref[3] * ref[5])
    v1 = ddr1 + k2p * (dr1 - dy1) + k1p * (r1 - y1)
    v2 = ref[2] + k2w * (ref[1] - dy2) + k1w * (ref[0] - y2)
    assert L1 + E11 * ua + E12 * ub == pytest.approx(v1, rel=1e-9)
    assert L2 + E21 * ua + E22 * ub == pytest.approx(v2, rel=1e-9)
    assert (ctrl.y1, ctrl.y2) == (pytest.approx(y1), 90.0)


def test_zero_flux_guard_gives_a_finite_magnetising_voltage():
    """E is singular at phi = 0: the build-up law applies a DC alpha-axis voltage, no torque."""
    ctrl = IOLC(MOTOR, 2e-4, IOLCParams())
    ua, ub = ctrl.step((0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert ctrl.buildup and math.isfinite(ua) and ua > 0.0 and ub == 0.0
    ua, ub = ctrl.step((0.0, 0.0, 1e-9, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert ctrl.buildup and math.isfinite(ua) and math.isfinite(ub)


# ---------------------------------------------------------------------- (2) build-up, tracking
def test_flux_buildup_from_zero_and_speed_ramp_with_load():
    """Scenario start: zero flux, phi_ref 0 -> 0.8 Wb in 0.3 s at omega_ref = 0, then a
    0 -> 100 rad/s ramp at 40 rad/s^2 with a 2 N.m load switched on at the ramp start."""
    t_w = 0.5
    res = simulate(3.5, make_ref(100.0, 40.0, t_w), load_ramp(2.0, t_w, dt=1e-9))
    t, phi, w = res['t'], res['phi'], res['w']
    # build-up law hands over to IOLC within ~25 ms (flux time constant Tr = 84 ms)
    assert not res['ctrl'].buildup
    # flux follows its ramp: after 0.1 s (handover transient over) within 1 % of phi_ref(end)
    m = t >= 0.1
    assert np.max(np.abs(phi[m] - res['phi_ref'][m])) < 0.01 * PHI_N
    # no torque is demanded at omega_ref = 0: the rotor stays (almost) still
    assert np.max(np.abs(w[t < t_w])) < 0.5
    # ramp tracking: the unknown load step makes the model velocity wrong by T_L/J, a step
    # k2 T_L/J on the error loop: dip 0.81 T_L/(J lambda_w) = 11.6 rad/s (module docstring);
    # 10 % margin for the discretisation. After 0.3 s (12/lambda_w) only the ramp end remains:
    # the reference acceleration jump dw = 40 rad/s^2 (its Dirac r'' is not fed forward) gives
    # e(t) = dw (t - lambda t^2/2) exp(-lambda t), at most 0.2306 dw/lambda_w = 0.23 rad/s.
    e = np.abs(w - res['w_ref'])
    dip = 2.0 * math.exp(-2.0) * 3.0 * 2.0 / (MOTOR.J * 40.0)
    assert 0.8 * dip < np.max(e[t >= t_w]) < 1.1 * dip
    assert np.max(e[t >= t_w + 0.3]) < 1.1 * 0.2306 * 40.0 / 40.0
    w_ss, phi_ss = steady(res)
    assert abs(w_ss - 100.0) < 0.005 * 100.0 and abs(phi_ss - PHI_N) < 0.01 * PHI_N
    # current and voltage stay reasonable (rated |i_s| ~ 3 A, limit Vdc/sqrt(3) = 311.8 V)
    assert np.max(res['i']) < 20.0
    assert np.max(res['u']) <= res['ctrl'].Vmax * (1 + 1e-12)


def test_speed_step_settles():
    """Speed step 0 -> 50 rad/s (no reference derivatives): settles to 0.5 % within 0.4 s.

    The triple-pole loop with integral (zeros of k2 s^2 + k1 s + k0) overshoots a raw step by
    ~20 %; the bound 30 % leaves margin, settling time ~ 10/lambda_w = 0.25 s.
    """
    res = simulate(1.3, make_ref(50.0, t_w=0.5, step=True))
    t, w = res['t'], res['w']
    assert np.max(w) < 1.3 * 50.0
    assert np.max(np.abs(w[t >= 0.9] - 50.0)) < 0.005 * 50.0
    assert np.max(res['i']) < 20.0


# ----------------------------------------------------------------------------- (3) rated load
@pytest.mark.parametrize('w_final', [100.0, 140.0])
def test_rated_load_steady_errors(w_final):
    """5 N.m at 100 and 140 rad/s, phi_ref 0.8 Wb, Ts = 200 us: flux error < 1 %, speed < 0.5 %.

    (Requirement tolerances; the steady state is constant in the flux frame, so the measured
    errors are ~1e-5 relative.) The integrator state must equal T_L (k2 - f_v/J)/(J k0), the
    load it absorbed (module docstring); 1 % covers the small discretisation contribution.
    """
    res = rated_load_run(w_final)
    w_ss, phi_ss = steady(res)
    assert abs(w_ss - w_final) < 0.005 * w_final
    assert abs(phi_ss - PHI_N) < 0.01 * PHI_N
    (_, _, _), (k2, _, k0) = res['ctrl'].params.gains()
    z_expected = T_RATED * (k2 - MOTOR.f_v / MOTOR.J) / (MOTOR.J * k0)
    assert res['ctrl'].z_w == pytest.approx(z_expected, rel=0.01)
    assert np.max(res['u']) <= res['ctrl'].Vmax * (1 + 1e-12)


def test_pd_law_without_integral_has_the_predicted_load_error():
    """Paper eq. 30 (PD) with dy2 from the model at T_L = 0: steady error
    T_L (k2 - f_v/J)/(J k1) = 71 rad/s for lambda_w = 40; the integral removes it (test above)."""
    p = IOLCParams(integral=False)
    res = simulate(2.4, make_ref(100.0), load_ramp(T_RATED, 1.2), params=p)
    (_, _, _), (k2, k1, _) = p.gains()
    e_pred = T_RATED * (k2 - MOTOR.f_v / MOTOR.J) / (MOTOR.J * k1)
    w_ss, _ = steady(res)
    # 2 %: the error is a linear consequence of the exact linearisation; the remaining
    # discretisation error of the PD loop is ~0.2 rad/s (see the ZOH test)
    assert 100.0 - w_ss == pytest.approx(e_pred, rel=0.02)


# ----------------------------------------------------------------------------- (4) ZOH compensation
def test_zoh_compensation_removes_the_flux_drift():
    """Held voltage lags the rotating flux by omega_s Ts/2 on average. Pure eq. 28-30 law (no
    integral, so nothing hides the effect), 140 rad/s, no load, Ts = 200 us: without the
    forward rotation the steady flux is off by > 2 % (measured ~3.3 %), with it < 1 %
    (measured ~0.02 %)."""
    errs = {}
    for zoh in (False, True):
        res = simulate(1.6, make_ref(140.0), params=IOLCParams(integral=False,
                                                              zoh_compensation=zoh))
        _, phi_ss = steady(res)
        errs[zoh] = abs(phi_ss - PHI_N) / PHI_N
    assert errs[False] > 0.02
    assert errs[True] < 0.01


def test_zoh_compensation_relieves_the_integrator():
    """With integral action the flux integrator can absorb the ZOH lag at steady state, but it
    then carries a much larger state (measured ~80x) that it must build up on every speed change
    (during which the flux error is larger)."""
    z = {}
    for zoh in (False, True):
        res = rated_load_run(140.0, params=IOLCParams(zoh_compensation=zoh))
        z[zoh] = abs(res['ctrl'].z_phi)
    assert z[False] > 10.0 * z[True]


# ----------------------------------------------------------------------------- (5) voltage limit
def test_voltage_limit_and_anti_windup():
    """Reduced DC link (Vdc = 400 V -> 230.9 V) and an aggressive speed step 0 -> 120 rad/s
    (steady need ~230 V): the request saturates, the vector never exceeds Vdc/sqrt(3), the
    integrators never grow while saturated (clamping) and the speed still settles: a plain
    freeze would keep the integrator charged during the step and lock the drive at the
    voltage-limited speed (~125 rad/s, measured before the clamping rule was introduced)."""
    p = IOLCParams(Vdc=400.0, lambda_w=60.0)
    plant = InductionMotor(MOTOR, n_sub=2)
    Ts = 2e-4
    ctrl = IOLC(MOTOR, Ts, p)
    ref = make_ref(120.0, t_w=0.4, step=True)
    vmax = 400.0 / math.sqrt(3.0)
    n_sat = 0
    w_log = []
    for k in range(int(2.0 / Ts)):
        z_before = (ctrl.z_phi, ctrl.z_w)
        ua, ub = ctrl.step(plant.x, ref(k * Ts))
        assert math.hypot(ua, ub) <= vmax * (1 + 1e-12)
        if ctrl.saturated:
            n_sat += 1
            assert abs(ctrl.z_phi) <= abs(z_before[0]) and abs(ctrl.z_w) <= abs(z_before[1])
        plant.step(ua, ub, 0.0, Ts)
        w_log.append(plant.x[4])
    assert n_sat > 10
    w_log = np.array(w_log)
    assert np.max(w_log) < 1.3 * 120.0
    assert np.max(np.abs(w_log[-1000:] - 120.0)) < 0.005 * 120.0


# ----------------------------------------------------------------------------- (6) sample time
def test_ts_100us_gives_the_same_steady_state():
    """Ts = 100 us vs 200 us under rated load at 140 rad/s: steady speed and flux within 1 %."""
    a = steady(rated_load_run(140.0, Ts=2e-4))
    b = steady(rated_load_run(140.0, Ts=1e-4))
    assert abs(a[0] - b[0]) < 0.01 * 140.0
    assert abs(a[1] - b[1]) < 0.01 * PHI_N
    assert abs(b[0] - 140.0) < 0.005 * 140.0 and abs(b[1] - PHI_N) < 0.01 * PHI_N


# ----------------------------------------------------------------------------- (7) robustness
@pytest.mark.parametrize('t_change', [0.0, 1.6])
def test_robust_to_plus_50_percent_resistances(t_change):
    """Plant Rs, Rr +50 % (from the start, or stepped at 1.6 s under rated load), controller on
    nominal parameters: stable (bounded current), speed error < 1 % and flux error < 1 % thanks
    to the integrators (the controller uses the true flux, so y1 is regulated too)."""
    res = rated_load_run(100.0, r_factor=1.5, t_r_change=t_change)
    assert res['plant'].coeffs.Rr == pytest.approx(1.5 * MOTOR.Rr)
    assert np.all(np.isfinite(res['i'])) and np.max(res['i']) < 20.0
    w_ss, phi_ss = steady(res)
    assert abs(w_ss - 100.0) < 0.01 * 100.0
    assert abs(phi_ss - PHI_N) < 0.01 * PHI_N


# ----------------------------------------------------------------------------- misc
def test_reset_and_determinism():
    """Same inputs -> bitwise-same outputs; reset() returns to the initial behaviour."""
    x = (1.0, 0.5, 0.6, -0.4, 50.0)
    ref = (60.0, 0.0, 0.0, 0.8, 0.0, 0.0)
    ctrl = IOLC(MOTOR, 2e-4, IOLCParams())
    first = [ctrl.step(x, ref) for _ in range(5)]
    assert ctrl.z_w > 0.0
    ctrl.reset()
    assert (ctrl.z_phi, ctrl.z_w, ctrl.saturated, ctrl.buildup) == (0.0, 0.0, False, True)
    again = [ctrl.step(x, ref) for _ in range(5)]
    assert first == again


def test_zero_flux_reference_does_not_cycle_between_laws():
    """phi_ref = 0 for ever: the build-up law magnetises to phi_min, then IOLC holds the floored
    reference phi_min (no return to build-up, which needs |phi| < phi_min/2). 2 % on the held flux
    is generous: after 0.5 s (= 75/lambda_phi) the flux loop has long settled."""
    res = simulate(0.5, lambda t: (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    ctrl = res['ctrl']
    assert not ctrl.buildup
    handover = np.argmax(res['phi'] >= ctrl.params.phi_min)
    assert np.all(res['phi'][handover:] >= 0.5 * ctrl.params.phi_min)
    assert res['phi'][-1] == pytest.approx(ctrl.params.phi_min, rel=0.02)
    assert np.max(np.abs(res['w'])) < 0.1
