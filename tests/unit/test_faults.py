"""Unit tests of imftc_plant.faults (paper eq. 1, 6-7, 8-11 and per-phase sensor faults).

Tolerances: currents here are O(1-10 A). Each measured value is a handful of float64
operations (inverse Clarke, <= 5 additions, Clarke), so the rounding error is a few ulp of
~10 A, i.e. < 1e-14 A; TOL = 1e-12 A leaves a 100x margin yet is ~10 orders of magnitude below
any fault amplitude used (>= 0.05 A), so a wrong formula cannot pass.
"""
import math

import numpy as np
import pytest

from imftc_common.motor_params import MotorParams
from imftc_plant.faults import (
    SENSOR_FAULTS, DropoutFault, DynamicsFault, DynamicsFaultSource, GainFault, HarmonicComponent,
    HarmonicFault, NoiseFault, OffsetFault, SensorFaultInjector, StuckFault, dynamics_fault,
    exosystem_state, harmonic_exosystem, parse_dynamics_faults, parse_sensor_faults)
from imftc_plant.motor import clarke, derivatives, inverse_clarke

TOL = 1e-12
SQ3 = math.sqrt(3.0)


def currents(t):
    """A 50 Hz balanced 'true' current, 6 A peak: a realistic test input."""
    w = 2 * math.pi * 50.0
    return 6.0 * math.cos(w * t + 0.3), 6.0 * math.sin(w * t + 0.3)


def eq7(components, t):
    """Paper eq. 7 written independently of the module."""
    f1 = sum(c.amplitude * math.sin(2 * math.pi * c.frequency_hz * t + c.phase)
             for c in components)
    f2 = sum(c.amplitude * math.cos(2 * math.pi * c.frequency_hz * t + c.phase)
             for c in components)
    return f1, f2


COMPS = (HarmonicComponent(50.0, 0.8, 0.1), HarmonicComponent(150.0, 0.3, -1.2),
         HarmonicComponent(-250.0, 0.15, 2.0))


# ---------------------------------------------------------------------------------------------
# No-fault path
# ---------------------------------------------------------------------------------------------
def test_no_fault_returns_inputs_bitwise():
    inj = SensorFaultInjector([OffsetFault('a', 1.0, 2.0, bias=0.5)], seed=3)
    # Show the check is meaningful: the Clarke round trip is NOT bitwise for some inputs.
    rng = np.random.default_rng(0)
    samples = [(float(a), float(b)) for a, b in rng.normal(0, 5, (200, 2))]
    assert any(clarke(*inverse_clarke(a, b)) != (a, b) for a, b in samples)
    for t in (0.0, 0.5, np.nextafter(1.0, -math.inf), 2.0, 10.0):   # outside [1, 2)
        for a, b in samples[:20] + [(-0.0, 0.0), (0.1 + 0.2, -1e-300)]:
            ma, mb = inj.measure(t, a, b)
            assert ma is a and mb is b
        ma, mb = inj.measure(t, -0.0, math.nan)
        assert math.copysign(1.0, ma) == -1.0 and math.isnan(mb)
    assert inj.last_error() == (0.0,) * 5
    assert SensorFaultInjector([], seed=0).measure(0.3, 1.25, -2.5) == (1.25, -2.5)


# ---------------------------------------------------------------------------------------------
# Harmonic fault, paper eq. 6-7 (alpha-beta) and eq. 8-11 (exosystem)
# ---------------------------------------------------------------------------------------------
def test_harmonic_alpha_beta_matches_eq7_sample_by_sample():
    start, end = 0.02, 0.05
    inj = SensorFaultInjector([HarmonicFault('alpha_beta', start, end,
                                           components=COMPS)], seed=0)
    n_on = 0
    for k in range(700):
        t = k * 1e-4
        ia, ib = currents(t)
        ma, mb = inj.measure(t, ia, ib)
        if start <= t < end:
            n_on += 1
            f1, f2 = eq7(COMPS, t)
            assert ma - ia == pytest.approx(f1, abs=TOL)
            assert mb - ib == pytest.approx(f2, abs=TOL)
            e = inj.last_error()
            assert (e[0], e[1]) == pytest.approx((f1, f2), abs=TOL)
            # per-phase errors are the inverse Clarke of (F_hs1, F_hs2)
            assert e[2:] == pytest.approx(inverse_clarke(f1, f2), abs=TOL)
        else:
            assert (ma, mb) == (ia, ib)
    assert n_on == 300


def test_alpha_beta_fast_path_equals_general_chain():
    # A zero-bias offset forces the full a,b,c chain; by linearity of Clarke it must add
    # exactly eq. 7, so both paths agree to rounding.
    h = HarmonicFault('alpha_beta', 0.0, components=COMPS)
    fast = SensorFaultInjector([h], seed=0)
    full = SensorFaultInjector([h, OffsetFault('a', 0.0, bias=0.0)], seed=0)
    for k in range(200):
        t = k * 3.7e-4
        ia, ib = currents(t)
        assert fast.measure(t, ia, ib) == pytest.approx(full.measure(t, ia, ib), abs=TOL)


def test_exosystem_eq8_to_11_reproduces_eq7():
    lam, th1, th2 = harmonic_exosystem(COMPS)
    assert lam.shape == (6, 6)
    assert list(th1) == [1, 0, 1, 0, 1, 0] and list(th2) == [0, 1, 0, 1, 0, 1]  # eq. 11
    for t in np.linspace(0.0, 0.1, 37):
        psi = exosystem_state(COMPS, t)
        f1, f2 = eq7(COMPS, t)
        assert th1 @ psi == pytest.approx(f1, abs=TOL)     # eq. 10 == eq. 6-7
        assert th2 @ psi == pytest.approx(f2, abs=TOL)
        # eq. 8: psi' = lambda_f psi, analytic derivative of A sin / A cos
        dpsi = []
        for c in COMPS:
            w = 2 * math.pi * c.frequency_hz
            dpsi += [c.amplitude * w * math.cos(w * t + c.phase),
                     -c.amplitude * w * math.sin(w * t + c.phase)]
        # |psi'| up to 0.8*2*pi*250 ~ 1e3: relative rounding 1e-15 -> 1e-9 abs margin
        assert lam @ psi == pytest.approx(dpsi, abs=1e-9)


def test_single_phase_harmonic_through_clarke():
    # i_a += A sin(wt+phi): alpha += (2/3) A sin(wt+phi), beta unchanged (phase a has no
    # beta component in the amplitude-invariant Clarke transform).
    c = HarmonicComponent(100.0, 0.5, 0.4)
    inj = SensorFaultInjector([HarmonicFault('a', 0.0, components=(c,))], seed=0)
    for k in range(100):
        t = k * 1.3e-4
        ia, ib = currents(t)
        ma, mb = inj.measure(t, ia, ib)
        h = 0.5 * math.sin(2 * math.pi * 100.0 * t + 0.4)
        assert ma - ia == pytest.approx(2.0 * h / 3.0, abs=TOL)
        assert mb - ib == pytest.approx(0.0, abs=TOL)
        assert inj.last_error()[2] == pytest.approx(h, abs=TOL)


# ---------------------------------------------------------------------------------------------
# Offset, gain, dropout: closed-form alpha-beta effect (derived from the Clarke matrix)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize('channel, expected', [
    # alpha = (2/3)(a - b/2 - c/2), beta = (b - c)/sqrt(3), applied to a bias d on one phase
    ('a', (2.0 / 3.0, 0.0)),
    ('b', (-1.0 / 3.0, 1.0 / SQ3)),
    ('c', (-1.0 / 3.0, -1.0 / SQ3)),
])
def test_offset_bias_seen_through_clarke(channel, expected):
    d = 0.25
    inj = SensorFaultInjector([OffsetFault(channel, 0.1, 0.2, bias=d)], seed=0)
    for t in (0.05, 0.1, 0.15, np.nextafter(0.2, 0.0), 0.2, 0.3):
        ia, ib = currents(t)
        ma, mb = inj.measure(t, ia, ib)
        on = 0.1 <= t < 0.2
        assert ma - ia == pytest.approx(on * d * expected[0], abs=TOL)
        assert mb - ib == pytest.approx(on * d * expected[1], abs=TOL)
        if on:   # the bias vector has magnitude 2d/3 whichever phase carries it
            assert math.hypot(ma - ia, mb - ib) == pytest.approx(2 * d / 3, abs=TOL)
            e = inj.last_error()
            assert e['abc'.index(channel) + 2] == pytest.approx(d, abs=TOL)


def test_gain_error_through_clarke():
    g = 0.1
    inj_a = SensorFaultInjector([GainFault('a', 0.0, gain_error=g)], seed=0)
    inj_b = SensorFaultInjector([GainFault('b', 0.0, gain_error=g)], seed=0)
    for k in range(50):
        t = k * 4.1e-4
        ia, ib = currents(t)
        # phase a gain: alpha scaled by (1 + 2g/3), beta untouched
        ma, mb = inj_a.measure(t, ia, ib)
        assert ma == pytest.approx((1 + 2 * g / 3) * ia, abs=TOL)
        assert mb == pytest.approx(ib, abs=TOL)
        # phase b gain: error g*x_b on phase b -> (-g x_b / 3, g x_b / sqrt(3))
        xb = -0.5 * ia + 0.5 * SQ3 * ib
        ma, mb = inj_b.measure(t, ia, ib)
        assert ma - ia == pytest.approx(-g * xb / 3, abs=TOL)
        assert mb - ib == pytest.approx(g * xb / SQ3, abs=TOL)


def test_dropout_through_clarke():
    inj_a = SensorFaultInjector([DropoutFault('a', 0.01, 0.02)], seed=0)
    inj_b = SensorFaultInjector([DropoutFault('b', 0.01, 0.02)], seed=0)
    for k in range(300):
        t = k * 1e-4
        ia, ib = currents(t)
        on = 0.01 <= t < 0.02
        ma, mb = inj_a.measure(t, ia, ib)
        # a = 0 and b + c = -a  ->  alpha_meas = (2/3)(a/2) = alpha/3, beta unchanged
        assert ma == pytest.approx(ia / 3 if on else ia, abs=TOL)
        assert mb == pytest.approx(ib, abs=TOL)
        # b = 0 -> alpha_meas = 5 alpha/6 + beta/(2 sqrt3), beta_meas = alpha/(2 sqrt3) + beta/2
        ma, mb = inj_b.measure(t, ia, ib)
        if on:
            assert ma == pytest.approx(5 * ia / 6 + ib / (2 * SQ3), abs=TOL)
            assert mb == pytest.approx(ia / (2 * SQ3) + ib / 2, abs=TOL)
            assert inj_b.last_error()[3] == pytest.approx(-(-0.5 * ia + 0.5 * SQ3 * ib),
                                                          abs=TOL)
        else:
            assert (ma, mb) == (ia, ib)


# ---------------------------------------------------------------------------------------------
# Stuck
# ---------------------------------------------------------------------------------------------
def test_stuck_holds_first_active_sample_then_releases():
    start, end = 0.01055, 0.02   # between samples: first active sample is t = 0.0106
    inj = SensorFaultInjector([StuckFault('a', start, end)], seed=0)
    frozen = None
    for k in range(300):
        t = k * 1e-4
        ia, ib = currents(t)
        ma, mb = inj.measure(t, ia, ib)
        xa, xb, xc = inverse_clarke(ia, ib)
        if start <= t < end:
            if frozen is None:
                frozen = xa          # value of the (healthy) sensor at the first active sample
                assert t == pytest.approx(0.0106)
            # measured a = frozen; b, c are still true
            assert ma == pytest.approx(clarke(frozen, xb, xc)[0], abs=TOL)
            assert mb == pytest.approx(ib, abs=TOL)
            assert inj.last_error()[2] + xa == pytest.approx(frozen, abs=TOL)
        else:
            assert (ma, mb) == (ia, ib)
    assert frozen is not None


def test_stuck_at_given_value_and_memory_cleared_after_end():
    inj = SensorFaultInjector([StuckFault('c', 1.0, 2.0, value=3.0),
                               StuckFault('b', 1.0, 2.0)], seed=0)
    for t, (ia, ib) in ((1.0, (1.0, 2.0)), (1.5, (-4.0, 0.5))):
        ma, mb = inj.measure(t, ia, ib)
        xa = inverse_clarke(ia, ib)[0]
        b0 = inverse_clarke(1.0, 2.0)[1]          # b frozen at t = 1.0
        assert (ma, mb) == pytest.approx(clarke(xa, b0, 3.0), abs=TOL)
    inj.measure(2.5, 0.0, 0.0)                    # both ended: memory dropped
    ma, mb = inj.measure(1.2, 5.0, -1.0)          # time went back into the window: re-freeze
    assert (ma, mb) == pytest.approx(clarke(5.0, inverse_clarke(5.0, -1.0)[1], 3.0), abs=TOL)


# ---------------------------------------------------------------------------------------------
# Noise
# ---------------------------------------------------------------------------------------------
def test_noise_std_mean_and_clarke_projection():
    s_a, s_b, s_c = 0.2, 0.1, 0.3
    inj = SensorFaultInjector([NoiseFault('a', 0.0, std=s_a),
                               NoiseFault('b', 0.0, std=s_b),
                               NoiseFault('c', 0.0, std=s_c)], seed=42)
    n = 200_000
    err = np.empty((n, 5))
    for k in range(n):
        t = k * 1e-4
        ia, ib = currents(t)
        inj.measure(t, ia, ib)
        err[k] = inj.last_error()
    # Sample std of N Gaussian draws has relative standard error 1/sqrt(2N) = 0.16 %;
    # rtol 1 % is > 6 sigma. Sample mean has standard error std/sqrt(N) = 0.0022 std;
    # atol 0.01 std is > 4.5 sigma.
    for j, s in ((2, s_a), (3, s_b), (4, s_c)):
        assert err[:, j].std() == pytest.approx(s, rel=0.01)
        assert abs(err[:, j].mean()) < 0.01 * s
    # Independent phases through Clarke: var(alpha) = (4/9)(s_a^2 + s_b^2/4 + s_c^2/4),
    # var(beta) = (s_b^2 + s_c^2)/3.
    assert err[:, 0].std() == pytest.approx(math.sqrt(4 / 9 * (s_a**2 + (s_b**2 + s_c**2) / 4)),
                                            rel=0.01)
    assert err[:, 1].std() == pytest.approx(math.sqrt((s_b**2 + s_c**2) / 3), rel=0.01)
    # Phase errors are uncorrelated (|r| standard error 1/sqrt(N) = 0.0022; 0.015 ~ 7 sigma)
    assert abs(np.corrcoef(err[:, 2], err[:, 3])[0, 1]) < 0.015


def test_noise_reproducible_with_seed_and_reset():
    faults = [NoiseFault('a', 0.01, 0.03, std=0.5),
              NoiseFault('b', 0.02, std=0.2)]

    def run(inj):
        return [inj.measure(k * 1e-4, *currents(k * 1e-4)) for k in range(3000)]

    inj = SensorFaultInjector(faults, seed=7)
    r1 = run(inj)
    r2 = run(SensorFaultInjector(faults, seed=7))
    assert r1 == r2                                          # bitwise
    inj.reset()
    assert run(inj) == r1                                     # reset restores the RNG
    assert run(SensorFaultInjector(faults, seed=8)) != r1
    # first noisy value is the documented draw: default_rng(seed).standard_normal(1024)[0]
    z = np.random.default_rng(7).standard_normal(1024)
    t = 0.01
    ia, ib = currents(t)
    fresh = SensorFaultInjector(faults, seed=7)
    fresh.measure(0.0, ia, ib)                                # inactive: no draw consumed
    fresh.measure(t, ia, ib)
    assert fresh.last_error()[2] == pytest.approx(0.5 * z[0], abs=TOL)


# ---------------------------------------------------------------------------------------------
# Overlapping faults and order
# ---------------------------------------------------------------------------------------------
def test_overlapping_faults_follow_documented_order():
    seed = 11
    faults = [HarmonicFault('alpha_beta', 0.0, components=COMPS[:2]),
              OffsetFault('a', 0.0, bias=0.2),
              GainFault('a', 0.0, gain_error=0.1),      # gain applies before offset
              GainFault('a', 0.0, gain_error=-0.05),    # gains multiply
              NoiseFault('b', 0.0, std=0.05),
              DropoutFault('c', 0.0)]                   # overrides the harmonic on c
    inj = SensorFaultInjector(faults, seed=seed)
    z = np.random.default_rng(seed).standard_normal(1024)
    for k in range(100):
        t = k * 2.3e-4
        ia, ib = currents(t)
        xa, xb, _ = inverse_clarke(ia, ib)
        ha, hb, _ = inverse_clarke(*eq7(COMPS[:2], t))
        m_a = 1.1 * 0.95 * xa + 0.2 + ha
        m_b = xb + hb + 0.05 * z[k]
        expected = clarke(m_a, m_b, 0.0)
        assert inj.measure(t, ia, ib) == pytest.approx(expected, abs=TOL)
        assert inj.truth(t, ia, ib)['n_active'] == 6


@pytest.mark.parametrize('order, expected_c', [(('stuck', 'dropout'), 0.0),
                                               (('dropout', 'stuck'), 5.0)])
def test_last_override_wins(order, expected_c):
    mk = {'stuck': StuckFault('c', 0.0, value=5.0),
          'dropout': DropoutFault('c', 0.0)}
    inj = SensorFaultInjector([mk[o] for o in order], seed=0)
    inj.measure(0.1, 1.0, 2.0)
    assert inj.last_error()[4] + inverse_clarke(1.0, 2.0)[2] == pytest.approx(expected_c,
                                                                               abs=TOL)


def test_stuck_freezes_prior_faults_and_ignores_later_ones():
    # offset active before the stuck onset is frozen in; an offset that starts later is masked
    inj = SensorFaultInjector([OffsetFault('a', 0.0, bias=0.5),
                               StuckFault('a', 1.0, 3.0),
                               OffsetFault('a', 2.0, bias=10.0)], seed=0)
    inj.measure(1.0, 2.0, 0.0)                    # a = 2 + 0.5 frozen
    for t in (1.5, 2.0, 2.9):
        inj.measure(t, -1.0, 1.0)
        assert inj.last_error()[2] + inverse_clarke(-1.0, 1.0)[0] == pytest.approx(2.5,
                                                                                    abs=TOL)
    inj.measure(3.0, -1.0, 1.0)                   # stuck over: both offsets apply
    assert inj.last_error()[2] == pytest.approx(10.5, abs=TOL)


# ---------------------------------------------------------------------------------------------
# truth() and determinism of a whole scenario
# ---------------------------------------------------------------------------------------------
def test_truth_reports_last_measure_without_consuming_noise():
    faults = [NoiseFault('a', 0.0, std=0.3), OffsetFault('b', 0.0, bias=1.0)]
    a = SensorFaultInjector(faults, seed=5)
    b = SensorFaultInjector(faults, seed=5)
    for k in range(50):
        t = k * 1e-4
        ia, ib = currents(t)
        ma = a.measure(t, ia, ib)
        tr = a.truth(t, ia, ib)                   # same sample: cached, no new draw
        assert (tr['i_alpha_meas'], tr['i_beta_meas']) == ma
        assert tr['alpha'] == ma[0] - ia and tr['beta'] == ma[1] - ib
        assert tr['b'] == pytest.approx(1.0, abs=TOL)
        tb = b.truth(t, ia, ib)                   # truth() alone performs the measurement
        assert (tb['i_alpha_meas'], tb['i_beta_meas']) == ma


def test_full_scenario_bitwise_deterministic():
    faults = parse_sensor_faults([
        {'type': 'harmonic', 'channel': 'alpha_beta', 'start': 0.01, 'end': 0.04,
         'components': [{'frequency_hz': 50, 'amplitude': 0.5}]},
        {'type': 'noise', 'channel': 'a', 'start': 0.0, 'std': 0.05},
        {'type': 'stuck', 'channel': 'b', 'start': 0.02, 'end': 0.03},
        {'type': 'gain', 'channel': 'c', 'start': 0.015, 'gain_error': 0.1}])

    def run():
        inj = SensorFaultInjector(faults, seed=123)
        out = []
        for k in range(600):
            t = k * 1e-4
            out.append(inj.measure(t, *currents(t)) + inj.last_error())
        return out

    assert run() == run()


# ---------------------------------------------------------------------------------------------
# Dynamics fault f_s (paper eq. 1)
# ---------------------------------------------------------------------------------------------
def test_dynamics_fault_values_window_and_sum():
    f1 = DynamicsFault(components=COMPS[:2], start=0.5, end=1.0)
    f2 = DynamicsFault(components=(HarmonicComponent(10.0, 20.0, 0.3),), start=0.8)
    src = DynamicsFaultSource([f1, f2])
    for t in np.linspace(0.0, 1.5, 301):
        exp1 = eq7(COMPS[:2], t) if 0.5 <= t < 1.0 else (0.0, 0.0)
        exp2 = eq7(f2.components, t) if t >= 0.8 else (0.0, 0.0)
        expected = (exp1[0] + exp2[0], exp1[1] + exp2[1])
        got = dynamics_fault([f1, f2], t)
        assert got == pytest.approx(expected, abs=TOL)
        assert src(t) == got                      # fast source: same order, bitwise
    assert dynamics_fault([f1], 1.0) == (0.0, 0.0)        # end excluded
    assert dynamics_fault([f1], 0.5) == pytest.approx(eq7(COMPS[:2], 0.5), abs=TOL)
    assert src(0.1) == (0.0, 0.0)


def test_dynamics_fault_enters_only_current_derivatives():
    # gamma = [I2; 0] (eq. 4): f_s adds to di_s_alpha/dt, di_s_beta/dt and nothing else.
    c = MotorParams().coefficients()
    fs = dynamics_fault([DynamicsFault(COMPS, 0.0)], 0.0123)
    args = (c, 1.0, -2.0, 0.5, 0.3, 100.0, 50.0, -20.0, 2.0)
    d0 = derivatives(*args)
    d1 = derivatives(*args, *fs)
    diff = [x - y for x, y in zip(d1, d0)]
    # di/dt ~ 1e3 A/s, so rounding ~1e-13; 1e-9 is a safe absolute bound
    assert diff == pytest.approx([fs[0], fs[1], 0.0, 0.0, 0.0], abs=1e-9)


# ---------------------------------------------------------------------------------------------
# Validation and parsing
# ---------------------------------------------------------------------------------------------
def test_parse_valid_config():
    sf = parse_sensor_faults([
        {'type': 'harmonic', 'channel': 'alpha_beta', 'start': 12, 'end': None,
         'components': [{'frequency_hz': 50, 'amplitude': 1, 'phase': 0.5},
                        {'frequency_hz': 150, 'amplitude': 0.2}]},
        {'type': 'offset', 'channel': 'a', 'start': 1, 'end': 'inf', 'bias': -0.1},
        {'type': 'stuck', 'channel': 'b', 'start': 1, 'end': 2, 'value': None},
        {'type': 'dropout', 'channel': 'c', 'start': 1, 'end': float('inf')}])
    assert sf[0].components == (HarmonicComponent(50.0, 1.0, 0.5),
                                HarmonicComponent(150.0, 0.2, 0.0))
    assert sf[0].end == math.inf and sf[1].end == math.inf and sf[1].bias == -0.1
    assert sf[2].value is None and sf[2].end == 2.0
    df = parse_dynamics_faults([{'type': 'dynamics_harmonic', 'start': 12.0,
                                 'components': [{'frequency_hz': 5, 'amplitude': 30}]}])
    assert df == (DynamicsFault((HarmonicComponent(5.0, 30.0, 0.0),), 12.0, math.inf),)
    assert parse_sensor_faults(None) == () and parse_dynamics_faults([]) == ()


@pytest.mark.parametrize('item, match', [
    ({'type': 'offset', 'channel': 'a', 'start': 0, 'bias': 1, 'amplitued': 1},
     r'^faults\.sensor\[0\]\.amplitued: unknown key'),
    ({'type': 'wobble', 'channel': 'a', 'start': 0}, r'^faults\.sensor\[0\]\.type:'),
    ({'channel': 'a', 'start': 0}, r'^faults\.sensor\[0\]\.type: missing'),
    ({'type': 'offset', 'channel': 'a', 'start': 0}, r'^faults\.sensor\[0\]\.bias: missing'),
    ({'type': 'offset', 'channel': 'a', 'start': 0, 'bias': 1, 'std': 1},
     r'^faults\.sensor\[0\]\.std: not valid for type'),
    ({'type': 'offset', 'channel': 'alpha_beta', 'start': 0, 'bias': 1},
     r'^faults\.sensor\[0\]\.channel:'),
    ({'type': 'harmonic', 'channel': 'd', 'start': 0,
      'components': [{'frequency_hz': 1, 'amplitude': 1}]}, r'^faults\.sensor\[0\]\.channel:'),
    ({'type': 'noise', 'channel': 'a', 'start': 0, 'std': -1}, r'^faults\.sensor\[0\]\.std:'),
    ({'type': 'noise', 'channel': 'a', 'start': 1, 'end': 1, 'std': 1},
     r'^faults\.sensor\[0\]\.end: must be > start'),
    ({'type': 'gain', 'channel': 'a', 'start': math.nan, 'gain_error': 0.1},
     r'^faults\.sensor\[0\]\.start:'),
    ({'type': 'gain', 'channel': 'a', 'start': 0, 'gain_error': math.inf},
     r'^faults\.sensor\[0\]\.gain_error:'),
    ({'type': 'gain', 'channel': 'a', 'start': 0, 'gain_error': True},
     r'^faults\.sensor\[0\]\.gain_error:'),
    ({'type': 'stuck', 'channel': 'a', 'start': 0, 'value': 'x'},
     r'^faults\.sensor\[0\]\.value:'),
    ({'type': 'harmonic', 'channel': 'a', 'start': 0, 'components': []},
     r'^faults\.sensor\[0\]\.components:'),
    ({'type': 'harmonic', 'channel': 'a', 'start': 0,
      'components': [{'freq': 1, 'amplitude': 1}]},
     r'^faults\.sensor\[0\]\.components\[0\]\.freq: unknown key'),
    ({'type': 'harmonic', 'channel': 'a', 'start': 0,
      'components': [{'frequency_hz': 1, 'amplitude': math.nan}]},
     r'^faults\.sensor\[0\]\.components\[0\]\.amplitude:'),
])
def test_parse_sensor_errors_name_the_key(item, match):
    with pytest.raises(ValueError, match=match):
        parse_sensor_faults([item])


def test_parse_error_index_and_dynamics_errors():
    ok = {'type': 'dropout', 'channel': 'a', 'start': 0}
    with pytest.raises(ValueError, match=r'^faults\.sensor\[1\]\.std: unknown key|'
                                         r'^faults\.sensor\[1\]\.std: not valid'):
        parse_sensor_faults([ok, dict(ok, std=1.0)])
    with pytest.raises(ValueError, match=r'^faults\.sensor\[0\]: must be a mapping'):
        parse_sensor_faults(['offset'])
    comps = [{'frequency_hz': 5, 'amplitude': 1}]
    with pytest.raises(ValueError, match=r'^faults\.dynamics\[0\]\.type:'):
        parse_dynamics_faults([{'type': 'harmonic', 'start': 0, 'components': comps}])
    with pytest.raises(ValueError, match=r'^faults\.dynamics\[0\]\.channel: unknown key'):
        parse_dynamics_faults([{'channel': 'a', 'start': 0, 'components': comps}])
    with pytest.raises(ValueError, match=r'^faults\.dynamics\[0\]\.components: missing'):
        parse_dynamics_faults([{'start': 0}])
    with pytest.raises(ValueError, match=r'^faults\.dynamics\[0\]\.end: must be > start'):
        parse_dynamics_faults([{'start': 2, 'end': 1, 'components': comps}])


def test_dataclass_validate_and_injector_checks():
    with pytest.raises(ValueError, match=r'^faults\[1\]\.std: must be >= 0'):
        SensorFaultInjector([DropoutFault('a', 0.0),
                             NoiseFault('b', 0.0, std=-0.1)], seed=0)
    with pytest.raises(TypeError, match='bias'):     # one class per type: only its own keys
        GainFault('a', 0.0, gain_error=0.1, bias=1.0)
    with pytest.raises(ValueError, match=r'^faults\[0\]\.end:'):
        DropoutFault('a', 0.0, end=math.nan).validate('faults[0]')
    with pytest.raises(ValueError, match=r'^seed:'):
        SensorFaultInjector([], seed=-1)
    with pytest.raises(ValueError, match=r'^faults\[0\]: must be a SensorFault'):
        SensorFaultInjector([{'type': 'dropout'}])
    with pytest.raises(ValueError, match=r'^faults\[0\]\.components:'):
        DynamicsFaultSource([DynamicsFault((), 0.0)])
    with pytest.raises(Exception):                 # frozen dataclass
        DropoutFault('a', 0.0).start = 1.0


def test_fault_type_registry_and_yaml_path():
    """One class per sensor fault type, registered once; the YAML parser takes the types and
    their keys from the registry and builds every type through the scenario builder."""
    assert set(SENSOR_FAULTS) == {'harmonic', 'offset', 'gain', 'stuck', 'dropout', 'noise'}
    items = [{'type': 'harmonic', 'channel': 'a', 'start': 0,
              'components': [{'frequency_hz': 1, 'amplitude': 1}]},
             {'type': 'offset', 'channel': 'a', 'start': 0, 'bias': 1},
             {'type': 'gain', 'channel': 'a', 'start': 0, 'gain_error': 0.1},
             {'type': 'stuck', 'channel': 'a', 'start': 0},
             {'type': 'dropout', 'channel': 'a', 'start': 0},
             {'type': 'noise', 'channel': 'a', 'start': 0, 'std': 0.1}]
    parsed = parse_sensor_faults(items)
    assert [type(f) for f in parsed] == list(SENSOR_FAULTS.values())
    assert all(f.type == d['type'] for f, d in zip(parsed, items))
    assert parsed[1].bias == 1.0 and isinstance(parsed[1].bias, float)
