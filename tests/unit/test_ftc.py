"""Unit tests of the FTC (paper section 5, eq. 39-43): residual, detection, reconstruction.

The plant is the project's InductionMotor driven OPEN LOOP (200 V / 35 Hz, after a DOL start),
and the FTC is given the TRUE flux/speed as the "observer estimate", so every residual is the
current model's own error (discretisation) plus the injected noise/fault.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from imftc_control.ftc import (FaultTolerance, FTCParams, PhasorFaultEstimator, exosystem,
                               steady_state_gain)
from imftc_common.motor_params import MotorParams
from imftc_plant.motor import InductionMotor

MOTOR = MotorParams()
COEF = MOTOR.coefficients()
TS = 200e-6
T0 = 0.6                      # DOL start settled
TONES = ((15.0, 0.6, 0.0), (35.0, 0.4, 0.5))   # the paper scenario's fault (Hz, A, rad)


def harmonic(t):
    """Paper eq. 7: F_1 = sum A sin(w t + phi), F_2 = sum A cos(w t + phi)."""
    fa = sum(A * math.sin(2 * math.pi * f * t + ph) for f, A, ph in TONES)
    fb = sum(A * math.cos(2 * math.pi * f * t + ph) for f, A, ph in TONES)
    return fa, fb


def run(params, T, t_fault=math.inf, sensor_scale=0.0, dyn_scale=0.0, noise=0.02, seed=0,
        plant_motor=MOTOR, V=200.0, f=35.0, probe=None):
    """Plant + FTC (with the true state as estimate). Returns per-sample arrays t, residual,
    detected, f_next (2), true sensor fault (2)."""
    plant = InductionMotor(plant_motor, n_sub=2)
    rng = np.random.default_rng(seed)
    ftc = FaultTolerance(params, TS, COEF)
    n = int(round(T / TS))
    w = 2 * math.pi * f
    x = [0.0] * 6
    out = []
    started = False
    for k in range(n):
        t = k * TS
        fa, fb = harmonic(t) if t >= t_fault else (0.0, 0.0)
        if started:
            ya = x[0] + sensor_scale * fa + noise * rng.standard_normal()
            yb = x[1] + sensor_scale * fb + noise * rng.standard_normal()
            ftc.step(ya, yb, x[:5])
            out.append((t, ftc.residual, float(ftc.detected), ftc.f_next[0], ftc.f_next[1],
                        sensor_scale * fa, sensor_scale * fb)
                       + ((probe(ftc),) if probe else ()))
        ua, ub = V * math.cos(w * t), V * math.sin(w * t)
        u_a, u_b = ua + ftc.u_ad[0], ub + ftc.u_ad[1]
        if t >= T0:
            if not started:          # the model starts from the true current, first period held
                ftc.i_model = (x[0], x[1])
                started = True
            ftc.hold(x[:5], u_a, u_b)
        x = list(plant.step(u_a, u_b, 0.0, TS, dyn_scale * fa, dyn_scale * fb))
    return np.array(out)


def test_healthy_residual_below_threshold():
    """No fault, 0.02 A noise: the model error is discretisation only (trapezoidal back-EMF,
    ~mA), the residual |r_a| + |r_b| is the noise (rms 0.02 A per axis -> max ~0.15 A over
    10k samples): it stays below the 0.3 A threshold and nothing is detected."""
    R = run(FTCParams(q=1e-6), T=2.6)
    assert R[:, 1].max() < 0.3
    assert R[:, 2].max() == 0.0


def test_sensor_fault_detected_and_reconstructed():
    """Paper-scenario harmonic sensor fault (15 Hz 0.6 A + 35 Hz 0.4 A) at t = 1.0 s: detected
    within n_confirm + a few samples; with q = 1e-6 (time constant ~0.3 s) the predicted fault
    f_next reconstructs it after 1.5 s to within the noise (rms error < 0.05 A vs 1 A peak)."""
    R = run(FTCParams(q=1e-6, frequencies_hz=(15.0, 35.0)), T=2.6, t_fault=1.0,
            sensor_scale=1.0)
    t = R[:, 0]
    t_det = t[np.argmax(R[:, 2] > 0.5)]
    assert R[:, 2].max() == 1.0 and 1.0 <= t_det < 1.0 + 0.01
    last = t > 2.3
    err = np.hypot(R[last, 3] - R[last, 5], R[last, 4] - R[last, 6])
    assert math.sqrt(np.mean(err ** 2)) < 0.05


def test_dynamics_fault_detected_quickly():
    """A 300 A/s + 200 A/s harmonic in the current dynamics (eq. 1, the paper_dynamics_fault
    scenario) drives the open-loop model residual to ~2 A (300 A/s through the a1 ~ -97 /s
    current pole at 15 Hz): detected within 10 ms. (The one-step prediction error is only
    Ts*f_s = 0.06 A, under the threshold: that is why detection uses the open-loop model.)"""
    R = run(FTCParams(fault_class='dynamics', q=1e-7, frequencies_hz=(15.0, 35.0)),
            T=1.2, t_fault=1.0, dyn_scale=500.0)
    t = R[:, 0]
    assert R[t < 1.0, 2].max() == 0.0
    t_det = t[np.argmax(R[:, 2] > 0.5)]
    assert R[:, 2].max() == 1.0 and t_det < 1.01


@pytest.mark.parametrize('q, max_gain', [(1e-6, 0.1), (1e-7, 0.05)])
def test_estimator_passes_tones_not_the_fundamental(q, max_gain):
    """Loop-stability rule of FTCParams.q: unit gain z -> f_next at the fault tones, small gain
    at the stator fundamental (25.5 Hz at 80 rad/s mech., p = 2), where the residual carries
    the observer's own flux/speed error. q = 1e-3 (old default) passes 77 % there."""
    Phi, Th = exosystem((15.0, 35.0), True, TS)
    L = steady_state_gain(Phi, Th, q, 1.0)
    M = Phi - np.outer(Phi @ L, Th)
    PL = Phi @ L

    def gain(f):
        z = np.exp(1j * 2 * math.pi * f * TS)
        return abs(Th @ np.linalg.solve(z * np.eye(len(L)) - M, PL))

    for f in (0.0, 15.0, 35.0):
        assert abs(gain(f) - 1.0) < 1e-3
    assert gain(2 * 80.0 / (2 * math.pi)) < max_gain
    assert gain(2 * 80.0 / (2 * math.pi)) > 0.0
    L3 = steady_state_gain(Phi, Th, 1e-3, 1.0)
    M3 = Phi - np.outer(Phi @ L3, Th)
    z = np.exp(1j * 2 * math.pi * 25.5 * TS)
    assert abs(Th @ np.linalg.solve(z * np.eye(len(L3)) - M3, Phi @ L3)) > 0.5


def _phasor_gain(est, f, v):
    """|T(e^{j w Ts}) v| / |v| of the phasor estimator z -> f_next, T = H (zI - M)^-1 Phi L."""
    Phi, H, L = est.Phi, est.H, est.L
    M = Phi @ (np.eye(Phi.shape[0]) - L @ H)
    z = np.exp(1j * 2 * math.pi * f * TS)
    w = H @ np.linalg.solve(z * np.eye(Phi.shape[0]) - M, Phi @ L @ v)
    return float(np.linalg.norm(w) / np.linalg.norm(v))


def test_phasor_estimator_passes_only_the_paper_sequence():
    """paper_dynamics_fault.yaml's estimator (phasor, no offset, q = 3e-6): the paper's fault
    (eq. 7: F_1 = A sin(w t), F_2 = A cos(w t), a NEGATIVE-sequence phasor) passes with unit
    gain, while the opposite-sequence images of the tones (+15, +35 Hz: 10.5 / 9.5 Hz from the
    +25.5 Hz stator frequency, inside the observers' speed-adaptation band) and the stator
    frequency itself (the observer's back-EMF error) are attenuated. The per-channel estimator
    of the same bandwidth passes the images with unit gain (the loop that grew slowly)."""
    params = FTCParams(fault_class='dynamics', frequencies_hz=(15.0, 35.0), include_dc=False,
                       phasor=True, q=3e-6)
    est = PhasorFaultEstimator(params, TS)
    neg = np.array([-1j, 1.0])       # (sin, cos)(w t) = Re(e^{j w t} (-j, 1))
    pos = np.array([1.0, -1j])       # (cos, sin)(w t): positive sequence
    for f in (15.0, 35.0):
        assert abs(_phasor_gain(est, f, neg) - 1.0) < 1e-3
        assert _phasor_gain(est, f, pos) < 0.15
    f_s = 2 * 80.0 / (2 * math.pi)   # stator frequency at 80 rad/s, positive sequence
    assert _phasor_gain(est, f_s, pos) < 0.1
    # per-channel estimator, same q: unit gain at the image (both sequences)
    Phi, Th = exosystem((15.0, 35.0), False, TS)
    L = steady_state_gain(Phi, Th, 3e-6, 1.0)
    M = Phi - np.outer(Phi @ L, Th)
    z = np.exp(1j * 2 * math.pi * 15.0 * TS)
    assert abs(abs(Th @ np.linalg.solve(z * np.eye(len(L)) - M, Phi @ L)) - 1.0) < 1e-3


def test_phasor_estimator_reconstructs_eq7_fault():
    """Time domain: z = the paper's two-tone fault (eq. 7, 300 / 200 A/s) plus white noise of
    the dynamics-fault measurement's size (~140 A/s rms): after 1 s the predicted fault f_next
    matches the next sample's fault within 10 % rms."""
    params = FTCParams(fault_class='dynamics', frequencies_hz=(15.0, 35.0), include_dc=False,
                       phasor=True, q=3e-6)
    est = PhasorFaultEstimator(params, TS)
    rng = np.random.default_rng(3)
    tones = ((15.0, 300.0, 0.0), (35.0, 200.0, 0.5))

    def fault(t):
        return (sum(A * math.sin(2 * math.pi * f * t + ph) for f, A, ph in tones),
                sum(A * math.cos(2 * math.pi * f * t + ph) for f, A, ph in tones))

    err, ref = [], []
    for k in range(int(1.5 / TS)):
        fa, fb = fault(k * TS)
        _, _, na, nb = est.step(fa + 140 * rng.standard_normal(), fb + 140 * rng.standard_normal())
        if k * TS >= 1.0:
            ta, tb = fault((k + 1) * TS)
            err.append((na - ta) ** 2 + (nb - tb) ** 2)
            ref.append(ta ** 2 + tb ** 2)
    assert math.sqrt(np.mean(err) / np.mean(ref)) < 0.1


def test_phasor_flag_validated():
    with pytest.raises(ValueError):
        FTCParams(phasor=1).validate()


def test_model_resistance_adaptation_removes_the_mismatch_residual():
    """Plant Rs = Rr x 1.8, FTC model nominal, open loop 60 V / 8 Hz (low speed, where the Rs
    drop is a large part of the voltage), true flux/speed as the estimate. Nominal model
    (gamma_r = 0): the residual exceeds the 0.3 A threshold (false alarm). gamma_r = 100 1/s:
    kappa reaches 1.8 within 5 % and the residual stays at noise level (< 0.2 A) from 0.3 s
    after the start of the model, no detection."""
    hot = MotorParams(Rs=1.8 * MOTOR.Rs, Rr=1.8 * MOTOR.Rr)
    kw = dict(T=1.6, plant_motor=hot, V=60.0, f=8.0, probe=lambda f: f.kappa)
    R0 = run(FTCParams(q=1e-6), **kw)
    assert R0[:, 1].max() > 0.3
    R = run(FTCParams(q=1e-6, gamma_r=100.0), **kw)
    late = R[:, 0] > T0 + 0.3
    assert R[late, 1].max() < 0.2
    assert R[:, 2].max() == 0.0
    assert R[-1, 7] == pytest.approx(1.8, rel=0.05)


def test_model_resistance_frozen_at_detection():
    """After detection the residual holds the fault: kappa must not move any more."""
    R = run(FTCParams(q=1e-6, gamma_r=100.0, frequencies_hz=(15.0, 35.0)), T=1.5,
            t_fault=1.0, sensor_scale=1.0, probe=lambda f: f.kappa)
    det = R[:, 2] > 0.5
    assert det.any()
    assert np.all(R[det, 7] == R[np.argmax(det), 7])


def test_arm_delay_and_gamma_r_validated():
    for kw, key in (({'gamma_r': -1.0}, 'gamma_r'), ({'arm_delay': -0.1}, 'arm_delay')):
        with pytest.raises(ValueError, match=key):
            FTCParams(**kw).validate()


def test_detection_waits_for_the_armed_flag():
    """FaultTolerance.step(armed=False) never counts towards detection (the controller arms it
    arm_delay after the flux reference settles); the residual is still computed."""
    ftc = FaultTolerance(FTCParams(q=1e-6), TS, COEF)
    x = [0.0] * 5
    for _ in range(20):
        ftc.step(5.0, 5.0, x, armed=False)
        ftc.hold(x, 0.0, 0.0)
    assert ftc.residual > 0.3 and not ftc.detected
    for _ in range(5):
        ftc.step(5.0, 5.0, x)
        ftc.hold(x, 0.0, 0.0)
    assert ftc.detected


# --------------------------------------------------------------------------------------------
# frequencies_hz: auto (issue 8)
# --------------------------------------------------------------------------------------------
def _tones_record(n, tones, noise=0.02, stator=None, seed=0):
    t = np.arange(n) * TS
    rng = np.random.default_rng(seed)
    z = np.zeros(n, complex)
    for f, A, ph in tones:            # eq. 7: f_a = A sin, f_b = A cos (negative sequence)
        z += A * (np.sin(2 * np.pi * f * t + ph) + 1j * np.cos(2 * np.pi * f * t + ph))
    if stator is not None:            # the observer's model error at the stator frequency
        z += 0.08 * np.exp(1j * 2 * np.pi * stator * t)
    return z + noise * (rng.standard_normal(n) + 1j * rng.standard_normal(n))


def test_identify_tones_two_unknown_tones():
    """0.25 s of residual with 13 Hz 0.6 A + 41 Hz 0.4 A, 0.02 A noise and a 0.08 A model error
    at the stator frequency (25.5 Hz): both tones within 0.2 % (the issue asks 2 %), amplitudes
    within 2 %, the stator-frequency line not taken (guard band, and below tone_min_amplitude)."""
    from imftc_control.ftc import identify_tones
    z = _tones_record(1250, ((13.0, 0.6, 0.0), (41.0, 0.4, 0.5)), stator=25.5)
    got = sorted(identify_tones(z, TS, 3, 0.1, 25.5))
    assert len(got) == 2
    for (f, a), (f0, a0) in zip(got, ((13.0, 0.6), (41.0, 0.4))):
        assert f == pytest.approx(f0, rel=2e-3)
        assert a == pytest.approx(a0, rel=2e-2)
    assert len(identify_tones(z, TS, 1, 0.1, 25.5)) == 1      # max_tones respected
    assert identify_tones(_tones_record(1250, ()), TS, 2, 0.1) == []   # noise only: nothing


def test_identify_tones_single_phase_harmonic_counts_once():
    """A phase-a sensor harmonic is alpha only: both sequences at +-17 Hz, one tone of
    amplitude A/2 per sequence, reported once."""
    from imftc_control.ftc import identify_tones
    t = np.arange(2500) * TS
    got = identify_tones(0.5 * np.sin(2 * np.pi * 17.0 * t) + 0j, TS, 2, 0.1)
    assert len(got) == 1 and got[0][0] == pytest.approx(17.0, rel=1e-3)


def test_auto_estimator_reconstructs_unknown_tones():
    """The FTC in auto mode on the open-loop plant (true state as estimate): 13 + 41 Hz fault at
    1.0 s, detected within 2 ms, frequencies identified within 2 % ident_window (0.2 s) later, and after 1.5 s
    the predicted fault reconstructs it to the noise level (rms error < 0.05 A of 1 A peak)."""
    global TONES
    saved = TONES
    TONES = ((13.0, 0.6, 0.0), (41.0, 0.4, 0.5))
    try:
        p = FTCParams(q=1e-6, frequencies_hz='auto', max_tones=2)
        ftc_ref = []
        R = run(p, T=2.6, t_fault=1.0, sensor_scale=1.0,
                probe=lambda f: ftc_ref.append(f) or f.identified_hz(2)[0])
        f_obj = ftc_ref[-1]
    finally:
        TONES = saved
    t = R[:, 0]
    t_det = t[np.argmax(R[:, 2] > 0.5)]
    assert 1.0 <= t_det < 1.002
    ident = t[np.argmax(R[:, 7] > 0)]
    assert ident <= t_det + p.ident_window + 2 * TS
    assert f_obj.identified_hz(2) == pytest.approx((13.0, 41.0), rel=0.02)
    last = t > 2.3
    err = np.hypot(R[last, 3] - R[last, 5], R[last, 4] - R[last, 6])
    assert math.sqrt(np.mean(err ** 2)) < 0.05
    assert f_obj.mode == 1


@pytest.mark.parametrize('kw, key', [
    (dict(frequencies_hz='auto', max_tones=0), 'ftc.max_tones'),
    (dict(frequencies_hz='tones'), 'ftc.frequencies_hz'),
    (dict(frequencies_hz='auto', phasor=True), 'ftc.phasor'),
    (dict(frequencies_hz='auto', ident_window=0.0), 'ftc.ident_window'),
    (dict(threshold=0.0), 'ftc.threshold'),
    (dict(threshold=-0.3), 'ftc.threshold'),
])
def test_bad_auto_configuration_names_the_key(kw, key):
    with pytest.raises(ValueError, match=key.replace('.', r'\.')):
        FTCParams(**kw).validate()


# --------------------------------------------------------------------------------------------
# phase-sensor faults: zero sequence + model residual isolation (issue 8)
# --------------------------------------------------------------------------------------------
def _phase_run(kind, phase, T=1.3, t_fault=1.0, noise=0.02, seed=1):
    """Open-loop plant (200 V / 35 Hz), three phase sensors with noise, ONE faulty from
    t_fault; the FTC gets (i_alpha, i_beta, i_0) as the injector publishes them and the true
    state as estimate. Returns (t_detected, t_isolated, phase, mode)."""
    from imftc_plant.motor import clarke, inverse_clarke
    plant = InductionMotor(MOTOR, n_sub=2)
    rng = np.random.default_rng(seed)
    ftc = FaultTolerance(FTCParams(q=1e-6, zero_threshold=0.1), TS, COEF)
    w = 2 * math.pi * 35.0
    x = [0.0] * 6
    started, stuck = False, None
    t_det = t_iso = None
    j = 'abc'.index(phase)
    for k in range(int(round(T / TS))):
        t = k * TS
        if started:
            m = [v + noise * rng.standard_normal() for v in inverse_clarke(x[0], x[1])]
            if t >= t_fault:
                if kind == 'offset':
                    m[j] += 0.5
                elif kind == 'gain':
                    m[j] *= 0.7
                elif kind == 'stuck':
                    stuck = m[j] if stuck is None else stuck
                    m[j] = stuck
                elif kind == 'dropout':
                    m[j] = 0.0
                else:
                    m[j] += 0.5 * math.sin(2 * math.pi * 17.0 * t)
            ya, yb = clarke(*m)
            ftc.step(ya, yb, x[:5], True, sum(m) / 3.0)
            if ftc.detected and t_det is None:
                t_det = t
            if ftc.phase and t_iso is None:
                t_iso = t
        ua, ub = 200.0 * math.cos(w * t), 200.0 * math.sin(w * t)
        if t >= T0:
            if not started:
                ftc.i_model = (x[0], x[1])
                started = True
            ftc.hold(x[:5], ua, ub)
        x = list(plant.step(ua, ub, 0.0, TS))
    return t_det, t_iso, ftc.phase, ftc.mode


@pytest.mark.parametrize('kind', ['offset', 'gain', 'stuck', 'dropout', 'harmonic'])
@pytest.mark.parametrize('phase', ['a', 'b', 'c'])
def test_phase_sensor_fault_isolated(kind, phase):
    """Each fault type on each phase: no detection before the fault, the right phase isolated
    within 50 ms of the onset (the issue's bound), two-sensor mode (3)."""
    t_det, t_iso, ph, mode = _phase_run(kind, phase)
    assert t_det is not None and t_det >= 1.0
    assert t_iso is not None and t_iso - 1.0 <= 0.050
    assert ph == 'abc'.index(phase) + 1 and mode == 3


def test_no_fault_no_phase_detection_with_twice_the_noise():
    t_det, t_iso, ph, mode = _phase_run('none', 'a', T=1.6, t_fault=math.inf, noise=0.04)
    assert t_det is None and ph == 0 and mode == 0


def test_alpha_beta_fault_is_not_a_phase_fault():
    """The paper's alpha-beta harmonic has no zero sequence: detected by the model residual,
    no phase isolated, exosystem mode (1) after the isolation window."""
    R = run(FTCParams(q=1e-6, frequencies_hz=(15.0, 35.0), zero_threshold=0.1), T=1.2,
            t_fault=1.0, sensor_scale=1.0, probe=lambda f: f.mode * 10 + f.phase)
    assert R[-1, 7] == 10


def test_two_sensor_current_drops_the_faulty_sensor():
    """Readings m = true + a 0.7 A error on sensor x: the rebuilt (i_alpha, i_beta) equal the
    true ones exactly (to rounding), for each x."""
    from imftc_observers.stages import two_sensor_current
    from imftc_plant.motor import clarke, inverse_clarke
    true = (1.3, -0.4)
    for x in range(3):
        m = list(inverse_clarke(*true))
        m[x] += 0.7
        ya, yb = clarke(*m)
        got = two_sensor_current(ya, yb, sum(m) / 3.0, x + 1)
        assert got == pytest.approx(true, abs=1e-12)


def test_fault_class_registry_names_modes_and_errors():
    """The FTC's fault classes are registered once (ftc.FAULT_CLASSES): the ftc.fault_class
    key accepts exactly their names, the /control/ftc mode of each is its contract name, and
    an unknown name is a one-line error naming the key and the registered names."""
    from imftc_common import contract as C
    from imftc_control import ftc as F
    assert set(F.FAULT_CLASSES) == {'sensor', 'dynamics'}
    assert C.FTC_MODES[F.FAULT_CLASSES['sensor'].mode] == 'sensor_exosystem'
    assert C.FTC_MODES[F.FAULT_CLASSES['dynamics'].mode] == 'dynamics_compensation'
    with pytest.raises(ValueError) as e:
        FTCParams(fault_class='actuator').validate()
    msg = str(e.value)
    assert msg.startswith('ftc.fault_class: ') and "'sensor'" in msg and "'dynamics'" in msg
    assert '\n' not in msg
