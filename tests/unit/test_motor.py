"""Induction-motor plant (imftc_plant.motor, paper eq. 1-5): physics checks.

* (a) DOL start through the simulator stages: synchronous speed and steady flux.
* (b) power balance of the model along a trajectory (energy conservation of eq. 1-2).
* (c) amplitude-invariant Clarke transform: round trip, amplitude invariance.
* (d) torque formula against the steady-state slip (equivalent-circuit) formula.
* (e) eq. 5 coefficients with scaled Rs/Rr.
* (f) MotorParams.validate() names the offending key.
"""
import cmath
import dataclasses
import math
import pathlib

import numpy as np
import pytest

from imftc_common import contract as C
from imftc_bringup.scenario import load
from imftc_common.motor_params import MotorParams
from imftc_plant.motor import InductionMotor, clarke, derivatives, inverse_clarke, torque_e

SCENARIOS = pathlib.Path(__file__).resolve().parents[2] / 'ros_ws' / 'scenarios'


# ---------------------------------------------------------------------------------------------
# (a) DOL start through the monolithic simulator's stages
# ---------------------------------------------------------------------------------------------
def test_dol_start_through_simulator():
    """311 V / 50 Hz, no load (dol_start.yaml): omega -> 2 pi 50 / p, |phi_r| -> Lm |i_s|.

    Expected steady flux: at (almost) zero slip the rotor current vanishes, so
    |phi_r| = Lm U / |Rs + j w_s Ls| = 0.4331 * 311 / |1.275 + j 314.16 * 0.4991| = 0.859 Wb.
    Tolerances (brief): speed 0.1 % (the f_v = 1e-4 N.m.s friction gives a slip < 0.02 %),
    flux 1 %.
    """
    from imftc_bringup.sim import simulate
    scn = load(SCENARIOS / 'dol_start.yaml')
    dec = C.codec(C.MOTOR_STATE)
    states = []

    def sink(k, payloads):
        states.append(dec.decode(payloads[1])[1])     # payloads in contract.ALL_TOPICS order

    n = simulate(scn, 'lo', False, sink=sink)
    assert n == scn.run.n_steps + 1 == len(states)
    x = np.array(states)
    omega = x[:, 4]
    phi = np.hypot(x[:, 2], x[:, 3])
    w_sync = 2 * math.pi * 50.0 / scn.motor.p
    assert abs(omega[-1] - 157.08) < 1e-3 * 157.08
    assert abs(omega[-1] - w_sync) < 1e-3 * w_sync
    last = slice(-int(0.2 / scn.run.Ts), None)      # last 0.2 s: steady (no oscillation left)
    assert np.ptp(omega[last]) < 1e-3 * w_sync
    assert np.all(np.abs(phi[last] - 0.859) < 0.01 * 0.859)
    m = scn.motor
    phi_theory = m.Lm * 311.0 / abs(complex(m.Rs, 2 * math.pi * 50.0 * m.Ls))
    assert abs(phi_theory - 0.859) < 0.01 * 0.859
    # the start is a real transient (the speed went through the whole range)
    assert omega[0] == 0.0 and np.max(omega) > 0.99 * w_sync


# ---------------------------------------------------------------------------------------------
# (b) power balance
# ---------------------------------------------------------------------------------------------
def _energy(m, i_a, i_b, p_a, p_b):
    """Magnetic energy (3/4)(Ls|i_s|^2 + 2 Lm i_s.i_r + Lr|i_r|^2), i_r = (phi_r - Lm i_s)/Lr."""
    r_a = (p_a - m.Lm * i_a) / m.Lr
    r_b = (p_b - m.Lm * i_b) / m.Lr
    return 0.75 * (m.Ls * (i_a ** 2 + i_b ** 2) + 2 * m.Lm * (i_a * r_a + i_b * r_b)
                   + m.Lr * (r_a ** 2 + r_b ** 2)), r_a, r_b


def test_power_balance_along_trajectory():
    """P_in = (3/2)(u.i_s) = (3/2)(Rs|i_s|^2 + Rr|i_r|^2) + T_e omega + dW/dt.

    A DOL start (311 V, 50 Hz) with a 2 N.m load from standstill: large currents, flux build-up
    and acceleration, so every term is large. The plant is integrated with RK4 at h = 10 us;
    the voltage is held over pairs of steps and the balance is checked at the middle sample of
    each pair, so the central difference (W_{k+1} - W_{k-1}) / 2h never straddles a voltage jump.
    Error budget: central difference h^2/6 W''' with W''' ~ (w_s)^2 dW/dt -> ~2e-6 relative
    (w_s = 314 rad/s; the electrical poles are slower, |a1| ~ 97 /s), RK4 ~ (w h)^5 -> 1e-12.
    A tolerance of 1e-4 of the input-power scale is 50x above that budget and 4-5 orders below
    any modelling error (a missing 3/2 or p in T_e gives a residual of the order of P_in).
    """
    m = MotorParams()
    mot = InductionMotor(m, n_sub=1)
    h = 1e-5
    A, w_s, T_L = 311.0, 2 * math.pi * 50.0, 2.0
    traj, volts = [list(mot.x)], []
    for k in range(30000):                        # 0.3 s
        t_hold = (k - k % 2) * h                  # voltage held over steps 2j and 2j+1
        u_a, u_b = A * math.cos(w_s * t_hold), A * math.sin(w_s * t_hold)
        volts.append((u_a, u_b))
        traj.append(list(mot.step(u_a, u_b, T_L, h)))
    x = np.array(traj)
    c = mot.coeffs
    W, r_a, r_b = _energy(m, x[:, 0], x[:, 1], x[:, 2], x[:, 3])
    ks = np.arange(1, len(x) - 1, 2)              # middle of each voltage pair
    u = np.array(volts)[ks]                       # u over [t_k, t_k+1] == over [t_k-1, t_k]
    i_a, i_b, p_a, p_b, w = (x[ks, j] for j in range(5))
    p_in = 1.5 * (u[:, 0] * i_a + u[:, 1] * i_b)
    p_cu = 1.5 * (m.Rs * (i_a ** 2 + i_b ** 2) + m.Rr * (r_a[ks] ** 2 + r_b[ks] ** 2))
    p_mech = np.array([torque_e(c, *v) for v in zip(i_a, i_b, p_a, p_b)]) * w
    dW = (W[ks + 1] - W[ks - 1]) / (2 * h)
    scale = np.max(np.abs(p_in))
    assert scale > 1e3 and np.max(np.abs(p_mech)) > 100.0 and np.max(np.abs(dW)) > 100.0
    resid = p_in - p_cu - p_mech - dW
    assert np.max(np.abs(resid)) < 1e-4 * scale
    # the mechanical side: J omega domega/dt = (T_e - T_L - f_v omega) omega
    dw = (x[ks + 1, 4] - x[ks - 1, 4]) / (2 * h)
    te = np.array([torque_e(c, *v) for v in zip(i_a, i_b, p_a, p_b)])
    assert np.max(np.abs(m.J * dw - (te - T_L - m.f_v * w))) < 1e-4 * np.max(np.abs(te))


def test_derivatives_energy_identity_pointwise():
    """Same balance with the exact derivative (chain rule on eq. 1-2 RHS) at random states:
    an algebraic identity, so only rounding (~1e-12 relative) is allowed."""
    m = MotorParams()
    c = m.coefficients(1.3, 0.7)                   # also holds with changed resistances
    m2 = dataclasses.replace(m, Rs=c.Rs, Rr=c.Rr)
    rng = np.random.default_rng(3)
    for _ in range(200):
        i_a, i_b = rng.normal(0, 10, 2)
        p_a, p_b = rng.normal(0, 1, 2)
        w = rng.uniform(-300, 300)
        u_a, u_b = rng.normal(0, 300, 2)
        d = derivatives(c, i_a, i_b, p_a, p_b, w, u_a, u_b, 0.0)
        # dW/dt = (3/2)(i_s.dpsi_s + i_r.dpsi_r), psi_s = Ls i_s + Lm i_r, psi_r = phi_r
        _, r_a, r_b = _energy(m2, i_a, i_b, p_a, p_b)
        dr_a = (d[2] - m.Lm * d[0]) / m.Lr
        dr_b = (d[3] - m.Lm * d[1]) / m.Lr
        dW = 1.5 * (i_a * (m.Ls * d[0] + m.Lm * dr_a) + i_b * (m.Ls * d[1] + m.Lm * dr_b)
                    + r_a * d[2] + r_b * d[3])
        p_in = 1.5 * (u_a * i_a + u_b * i_b)
        p_cu = 1.5 * (c.Rs * (i_a ** 2 + i_b ** 2) + c.Rr * (r_a ** 2 + r_b ** 2))
        p_mech = torque_e(c, i_a, i_b, p_a, p_b) * w
        scale = abs(p_in) + p_cu + abs(p_mech) + abs(dW)
        assert abs(p_in - p_cu - p_mech - dW) < 1e-10 * scale


# ---------------------------------------------------------------------------------------------
# (c) Clarke transform
# ---------------------------------------------------------------------------------------------
def test_clarke_round_trip_and_amplitude_invariance():
    """Exact identities: tolerances are rounding (1e-12 of the amplitude)."""
    rng = np.random.default_rng(5)
    for _ in range(100):
        al, be = rng.normal(0, 20, 2)
        a, b, cc = inverse_clarke(al, be)
        assert abs(a + b + cc) < 1e-12 * (abs(al) + abs(be))          # zero sequence free
        al2, be2 = clarke(a, b, cc)
        assert al2 == pytest.approx(al, abs=1e-12 * 40) and be2 == pytest.approx(be, abs=1e-12 * 40)
        # a zero-sequence component is removed by the forward transform
        z = rng.normal(0, 5)
        assert clarke(a + z, b + z, cc + z) == pytest.approx((al, be), abs=1e-11)
        # (a, b, c) -> (alpha, beta) -> (a, b, c) for a zero-sequence-free set
        x = rng.normal(0, 20, 2)
        abc = (x[0], x[1], -x[0] - x[1])
        assert inverse_clarke(*clarke(*abc)) == pytest.approx(abc, abs=1e-11)
        # amplitude invariance: a balanced set of amplitude A has |i_alpha_beta| = A
        A, th = rng.uniform(0.1, 50), rng.uniform(0, 2 * math.pi)
        abc = tuple(A * math.cos(th - k * 2 * math.pi / 3) for k in range(3))
        al, be = clarke(*abc)
        assert al == pytest.approx(A * math.cos(th), abs=1e-12 * A)
        assert be == pytest.approx(A * math.sin(th), abs=1e-12 * A)
        assert math.hypot(al, be) == pytest.approx(A, rel=1e-12)
    # the CONVENTIONS.md formulas literally
    assert clarke(1.0, 0.0, 0.0) == pytest.approx((2 / 3, 0.0))
    assert clarke(0.0, 1.0, -1.0) == pytest.approx((0.0, 2 / math.sqrt(3)))
    assert inverse_clarke(1.0, 0.0) == pytest.approx((1.0, -0.5, -0.5))


# ---------------------------------------------------------------------------------------------
# (d) torque formula against the steady-state slip formula
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize('omega', [150.0, 120.0, 160.0])
def test_torque_matches_steady_state_slip_formula(omega):
    """Held speed omega, balanced 311 V at 50 Hz; slip speed w_sl = w_s - p omega.

    Equivalent circuit (synchronous frame): Z = Rs + j w_s Ls + w_s w_sl Lm^2/(Rr + j w_sl Lr),
    I = U/|Z|, phi_r = Lm i_s/(1 + j x), x = w_sl Tr, and the slip formula
    T = (3/2) p (Lm^2/Lr) I^2 x/(1 + x^2) (motoring for w_sl > 0, generating for w_sl < 0).

    1. The phasor solution is an exact solution of eq. 1-2: derivatives() returns j w_s z for
       every state component (algebraic identity -> rounding tolerance 1e-12), and torque_e
       of that state equals the slip formula (1e-12).
    2. The RK4 plant started on it stays on it: 0.04 s (two periods) with the voltage held over
       h = 10 us at mid-step values; the ZOH sidebands at 100 kHz +- 50 Hz give a current
       ripple ~ U (w_s h/2) / (sigma Ls 2 pi 1e5) ~ 1e-5 A (3e-6 of I), hence 1e-4 relative.
       J = 1e6 keeps omega constant (5 N.m moves it by 2e-7 rad/s).
    """
    m = dataclasses.replace(MotorParams(), J=1.0e6, f_v=0.0)
    c = m.coefficients()
    U, w_s = 311.0, 2 * math.pi * 50.0
    w_sl = w_s - m.p * omega
    Tr = m.Lr / m.Rr
    xs = w_sl * Tr
    Z = complex(m.Rs, w_s * m.Ls) + w_s * w_sl * m.Lm ** 2 / complex(m.Rr, w_sl * m.Lr)
    i_s = U / Z                                   # phasor at t = 0, u = U (cos, sin) w_s t
    phi = m.Lm * i_s / complex(1.0, xs)
    I = abs(i_s)
    T_formula = 1.5 * m.p * m.Lm ** 2 / m.Lr * I ** 2 * xs / (1 + xs * xs)
    # 1. exact steady state
    d = derivatives(c, i_s.real, i_s.imag, phi.real, phi.imag, omega, U, 0.0, 0.0)
    for got, want in ((complex(d[0], d[1]), 1j * w_s * i_s), (complex(d[2], d[3]),
                                                              1j * w_s * phi)):
        assert abs(got - want) < 1e-10 * abs(want)   # sum of terms ~50x |want|: rounding
    T = torque_e(c, i_s.real, i_s.imag, phi.real, phi.imag)
    assert T == pytest.approx(T_formula, rel=1e-12)
    assert T == pytest.approx(c.k_T * (phi.conjugate() * i_s).imag, rel=1e-12)
    assert (T > 0) == (w_sl > 0)
    # 2. the integrated plant stays there
    mot = InductionMotor(m, n_sub=1, x0=[i_s.real, i_s.imag, phi.real, phi.imag, omega, 0.0])
    h = 1e-5
    for k in range(4000):
        t = (k + 0.5) * h
        mot.step(U * math.cos(w_s * t), U * math.sin(w_s * t), 0.0, h)
    x = mot.x
    t_end = 4000 * h
    rot = cmath.exp(1j * w_s * t_end)
    assert abs(complex(x[0], x[1]) - i_s * rot) < 1e-4 * I
    assert abs(complex(x[2], x[3]) - phi * rot) < 1e-4 * abs(phi)
    assert mot.torque_e() == pytest.approx(T_formula, rel=1e-4)
    assert abs(x[4] - omega) < 1e-6


# ---------------------------------------------------------------------------------------------
# (e) eq. 5 with scaled resistances
# ---------------------------------------------------------------------------------------------
def test_resistance_factors_change_coefficients_as_eq5():
    m = MotorParams()
    fs, fr = 1.5, 1.5
    c0 = m.coefficients()
    c = m.coefficients(fs, fr)
    Rs, Rr = m.Rs * fs, m.Rr * fr
    sigma = 1 - m.Lm ** 2 / (m.Ls * m.Lr)
    Tr = m.Lr / Rr
    assert c.Rs == Rs and c.Rr == Rr
    assert c.sigma == pytest.approx(sigma, rel=1e-14) and c0.sigma == c.sigma
    assert c.Tr == pytest.approx(Tr, rel=1e-14)
    assert c.a1 == pytest.approx(-(Rs + Rr * m.Lm ** 2 / m.Lr ** 2) / (sigma * m.Ls), rel=1e-14)
    assert c.a2 == pytest.approx(m.Lm / (sigma * m.Ls * m.Lr * Tr), rel=1e-14)
    assert c.a3 == pytest.approx(m.Lm / (sigma * m.Ls * m.Lr), rel=1e-14)
    assert c.a4 == pytest.approx(m.Lm / Tr, rel=1e-14)
    assert c.a5 == pytest.approx(-1 / Tr, rel=1e-14)
    assert c.g == pytest.approx(1 / (sigma * m.Ls), rel=1e-14)
    # resistance-free coefficients do not move; the Rr ones scale with the factor
    assert (c.a3, c.g, c.k_T) == (c0.a3, c0.g, c0.k_T)
    for key in ('a2', 'a4', 'a5'):
        assert getattr(c, key) == pytest.approx(fr * getattr(c0, key), rel=1e-14)
    # only Rs changed: a1 moves by -(fs-1) Rs/(sigma Ls), Rr terms untouched
    cs = m.coefficients(2.0, 1.0)
    assert cs.a1 - c0.a1 == pytest.approx(-m.Rs / (sigma * m.Ls), rel=1e-12)
    assert (cs.a2, cs.a4, cs.a5) == (c0.a2, c0.a4, c0.a5)
    # the plant applies them (and the stage publishes them in /motor/state)
    mot = InductionMotor(m)
    mot.set_resistance_factors(fs, fr)
    assert mot.coeffs == c
    mot.set_resistance_factors(1.0, 1.0)
    assert mot.coeffs == c0


def test_plant_stage_applies_parameter_change_window():
    """paper.yaml: Rs, Rr x1.5 for 14 <= t < 16 s, reported in /motor/state (Rs, Rr fields)."""
    from imftc_plant.stages import PlantStage
    scn = load(SCENARIOS / 'paper.yaml')
    st = PlantStage(scn)
    Ts = scn.run.Ts
    k14 = int(round(14.0 / Ts))
    k16 = int(round(16.0 / Ts))
    st._set_factors(k14 * Ts)
    assert st.state_values()[7:] == pytest.approx((1.5 * scn.motor.Rs, 1.5 * scn.motor.Rr))
    st._set_factors((k14 - 1) * Ts)
    assert st.state_values()[7:] == (scn.motor.Rs, scn.motor.Rr)
    st._set_factors(k16 * Ts)
    assert st.state_values()[7:] == (scn.motor.Rs, scn.motor.Rr)


# ---------------------------------------------------------------------------------------------
# (f) validate() names the key
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize('changes, key', [
    (dict(Ls=-0.1), 'motor.Ls:'),
    (dict(Lr=-0.4331), 'motor.Lr:'),
    (dict(Lm=0.0), 'motor.Lm:'),
    (dict(Rs=float('nan')), 'motor.Rs:'),
    (dict(Rr=-1.0), 'motor.Rr:'),
    (dict(J=0.0), 'motor.J:'),
    (dict(p=0), 'motor.p:'),
    (dict(f_v=-1e-3), 'motor.f_v:'),
    (dict(Lm=0.5), 'motor.Lm: Lm^2 must be < Ls*Lr'),                 # Lm^2 > Ls*Lr
    (dict(Ls=0.4, Lr=0.4, Lm=0.4), 'motor.Lm: Lm^2 must be < Ls*Lr'),  # sigma = 0 exactly
])
def test_validate_names_the_key(changes, key):
    m = dataclasses.replace(MotorParams(), **changes)
    with pytest.raises(ValueError) as e:
        m.validate()
    assert str(e.value).startswith(key)
    with pytest.raises(ValueError, match='drive.'):
        m.validate('drive')
    with pytest.raises(ValueError):
        InductionMotor(m)


def test_default_params_are_valid_and_paper_table2():
    m = MotorParams()
    m.validate()
    assert (m.Rs, m.Rr, m.Ls, m.Lr, m.Lm, m.J) == (1.275, 5.1498, 0.4991, 0.4331, 0.4331, 0.0035)
