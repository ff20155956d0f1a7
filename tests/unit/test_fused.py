"""The compiled closed loop (imftc_bringup/fused.py) against the Python stage loop of sim.py.

Both run the same stage kernels; the fused loop only removes the Python between them, so every
payload of every step must be the same bytes (the bag's content). The cases exercise every
kernel branch the shipped scenarios have: noise (pre-drawn blocks, refill events), harmonic
sensor faults with known and with identified frequencies (FFT identification events), the
dynamics fault class, a phase-sensor fault with isolation, the parameter change, both
observers, FTC off, the vehicle load; the open-loop controller and the MRAS have no kernel and
must fall back to the stage loop.
"""
from __future__ import annotations

import hashlib
import pathlib

import numpy as np
import pytest

from imftc_bringup import fused
from imftc_bringup.scenario import load
from imftc_bringup.sim import build_stages, record, simulate
from imftc_common import contract as C

SCN = pathlib.Path(__file__).resolve().parents[2] / 'ros_ws' / 'scenarios'


def digest(scn, observer, ftc, n, loop):
    h = hashlib.sha256()
    count = []

    def sink(k, payloads):
        count.append(k)
        for p in payloads:
            h.update(p)
    simulate(scn, observer, ftc, sink=sink, n_steps=n, loop=loop)
    assert count == list(range(n + 1))
    return h.hexdigest()


@pytest.mark.parametrize('name, observer, ftc, seconds', [
    ('smoke', 'lo', True, None),
    ('smoke', 'ekf', True, None),
    ('smoke', 'ekf', False, None),
    ('robust_base', 'lo', True, None),         # auto mode: identification events, Rs/Rr change
    ('robust_base', 'ekf', True, None),
    ('paper_dynamics_fault', 'lo', True, 12.5),   # dynamics fault class from 12 s
    ('phase_sensor_gain_b', 'ekf', True, 12.3),   # phase b isolated after 12 s
])
def test_fused_loop_payloads_equal_the_stage_loop(name, observer, ftc, seconds):
    scn = load(SCN / f'{name}.yaml')
    assert fused.available(build_stages(scn, observer, ftc))
    n = scn.run.n_steps if seconds is None else int(round(seconds / scn.run.Ts))
    assert digest(scn, observer, ftc, n, 'fused') == digest(scn, observer, ftc, n, 'stages')


def test_a_chunk_boundary_inside_an_event_step_changes_nothing(monkeypatch):
    # tiny chunks: events and chunk ends fall on many different steps
    scn = load(SCN / 'robust_base.yaml')
    n = int(round(3.6 / scn.run.Ts))
    ref = digest(scn, 'lo', True, n, 'stages')
    monkeypatch.setattr(fused, 'CHUNK', 7)
    assert digest(scn, 'lo', True, n, 'fused') == ref


@pytest.mark.parametrize('name, observer, stage', [('dol_start', 'lo', 'controller'),
                                                   ('smoke', 'mras', 'observer mras')])
def test_a_stage_without_a_kernel_runs_the_stage_loop(name, observer, stage):
    scn = load(SCN / f'{name}.yaml')
    stages = build_stages(scn, observer, True)
    assert not fused.available(stages) and [m.split(' (')[0] for m in fused.missing(stages)] == [
        stage]
    with pytest.raises(ValueError, match=f'no kernel for {stage}'):
        simulate(scn, observer, True, n_steps=10, loop='fused')
    with pytest.raises(ValueError, match='loop must be one of'):
        simulate(scn, observer, True, n_steps=10, loop='fuse')
    assert simulate(scn, observer, True, n_steps=10) == 11      # auto: the stage loop


def test_a_failing_event_hands_on_the_steps_completed_before_it():
    """An event handler that raises (robust_base: the first tone identification, mid-chunk):
    the steps completed before that step still reach rows(), equal to the stage loop's."""
    scn = load(SCN / 'robust_base.yaml')
    stages = build_stages(scn, 'lo', True)
    events = []

    def fail(code):
        events.append(code)
        raise RuntimeError('identification failed')
    stages[4].event = fail
    got = {}

    def rows(k0, arrays):
        for name, a in arrays.items():
            got.setdefault(name, []).append(a.copy())
    with pytest.raises(RuntimeError, match='identification failed'):
        fused.run(stages, scn.run.n_steps, scn, rows)
    state = np.concatenate(got[C.MOTOR_STATE.name])
    n = len(state)
    assert events and 0 < n < scn.run.n_steps and n % fused.CHUNK != 0
    ref = record(scn, 'lo', True, loop='stages')
    for name, parts in got.items():
        assert np.array_equal(np.concatenate(parts), ref[name][:n]), name
