"""ControllerStage.jit_step (imftc_control.controller_kernel) called directly, as the fused loop
calls it, against ControllerStage.step: bitwise equal outputs and state (issue 9 item 5).

Each case is one scenario's controller + FTC configuration driven by a synthetic, physically
plausible input sequence (rotating flux built up from zero, currents, a constant flux reference)
with a fault injected into the measured current after the arming delay, so that within a few
thousand steps the build-up law, the IOLC law, detection and the branch of the case run: the
sensor-fault exosystem correction (paper), the eq. 43 compensation (dynamics), the phase
isolation with two-sensor mode (phase_sensor_gain_b) and the tone identification event with
its estimator rebuild (unknown_tones). That the results are the physics of before is checked
by the bags (cmp against the reference bags of main), not here.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from imftc_bringup.scenario import load
from imftc_common import contract as C
from imftc_control.stages import ControllerStage

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TS = 2e-4
N = 4000
K_FAULT = 1600            # after paper-style arm delays (0.2 s = 1000 steps)


def _inputs(k, kind):
    """(est, meas, ref) of sample k in the contract's order (synthetic drive at ~16 Hz)."""
    t = k * TS
    phi = 0.8 * min(1.0, k / 300.0)
    th = 2.0 * math.pi * 16.0 * t
    i_a, i_b = 3.0 * math.cos(th + 0.9), 3.0 * math.sin(th + 0.9)
    x = {'i_s_alpha': i_a, 'i_s_beta': i_b, 'phi_r_alpha': phi * math.cos(th),
         'phi_r_beta': phi * math.sin(th), 'omega': 48.0, 'i_pred_alpha': i_a,
         'i_pred_beta': i_b}
    e_a = e_b = i_0 = 0.0
    if kind == 'phase':                # gain fault on the phase-b sensor from the start (the
        # synthetic currents are not the FTC's model's: the residual alone detects at arming)
        err = 0.5 * (-0.5 * i_a + 0.5 * math.sqrt(3.0) * i_b)       # 0.5 i_b
        e_a, e_b, i_0 = -err / 3.0, err / math.sqrt(3.0), err / 3.0
    elif k >= K_FAULT:
        tf = t - K_FAULT * TS
        if True:                       # eq. 7 harmonic, 13 + 41 Hz (two tones)
            e_a = 0.6 * math.sin(2 * math.pi * 13.0 * tf) + 0.4 * math.sin(2 * math.pi * 41 * tf)
            e_b = 0.6 * math.cos(2 * math.pi * 13.0 * tf) + 0.4 * math.cos(2 * math.pi * 41 * tf)
    noise = 0.01 * math.sin(7919.0 * k)
    m = {'i_alpha': i_a + e_a + noise, 'i_beta': i_b + e_b - noise, 'i_zero': i_0}
    r = {'omega_ref': 50.0, 'd_omega_ref': 0.0, 'dd_omega_ref': 0.0, 'phi_ref': 0.8,
         'd_phi_ref': 0.0, 'dd_phi_ref': 0.0}
    return tuple(np.array([d[f] for f in topic.fields]) for d, topic in (
        (x, C.ESTIMATE), (m, C.CURRENT_MEASURED), (r, C.REFERENCE)))


@pytest.mark.parametrize('scenario, kind, mode', [
    ('paper', 'harmonic', 1), ('paper_dynamics_fault', 'harmonic', 2),
    ('phase_sensor_gain_b', 'phase', 3), ('unknown_tones', 'harmonic', 1)])
def test_jit_step_equals_step(scenario, kind, mode):
    scn = load(os.path.join(ROOT, 'ros_ws', 'scenarios', f'{scenario}.yaml'))
    stage = ControllerStage(scn, True)
    twin = ControllerStage(scn, True)
    args = tuple(a.copy() for a in twin.jit_args)     # the fused loop's own copies
    f, events = stage.jit_step, 0
    volt = np.zeros(len(C.VOLTAGE.fields))
    ftc = np.zeros(len(C.FTC.fields))
    modes = set()
    for k in range(N):
        est, meas, ref = _inputs(k, kind)
        v_ref, f_ref = stage.step(tuple(est), tuple(meas), tuple(ref))
        code = f(est, meas, ref, volt, ftc, *args)
        while code:
            events += 1
            # the event acts on the twin's arrays: point them at the copies
            for a, b in zip(twin.jit_args, args):
                a[...] = b
            twin.event(code)
            for a, b in zip(twin.jit_args, args):
                b[...] = a
            code = f(est, meas, ref, volt, ftc, *args)
        assert volt.tolist() == list(v_ref) and ftc.tolist() == list(f_ref), k
        modes.add(f_ref[C.FTC.idx.mode])
    for a, b in zip(stage.jit_args, args):            # same state at the end, bitwise
        assert a.tobytes() == b.tobytes()
    assert {0.0, float(mode)} <= modes                # detected and reconfigured
    if scenario == 'unknown_tones':
        assert events >= 1
        # tones identified and the estimator rebuilt on them (what they are is physics, on
        # inputs the FTC's model does not follow: test_ftc.py checks it on the plant)
        assert ftc[C.FTC.idx.f1_hz] > 0.0
    else:
        assert events == 0


def test_open_loop_has_no_kernel():
    scn = load(os.path.join(ROOT, 'ros_ws', 'scenarios', 'dol_start.yaml'))
    stage = ControllerStage(scn, True)
    assert stage.jit_step is None
    volt, ftc = stage.step(*(tuple(a) for a in _inputs(0, 'harmonic')))
    assert volt[C.VOLTAGE.idx.u_alpha] > 0.0 and not any(ftc)
