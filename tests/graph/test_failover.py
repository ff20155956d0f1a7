"""Observer fail-over (issue 10, item 2): the standby takes over when the active observer stops.

Checked on paced smoke runs: the run completes (exit 0), /observer/estimate holds every step
exactly once, its frame_ids switch from the stopped observer to the standby at the first step the
stopped one did not publish, and the real speed over the 50 ms after the switch stays within
0.5 rad/s of the same run without any switch (the simulator with the first observer): the bound
of the swap test (tests/graph/test_graph.py), which a fail-over is, with the last published
estimate as the hand-over. With --no-failover, or once both observers are gone, the run stops as
before, naming the node.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time

import numpy as np

from conftest import (SMOKE, STOP_BOUND, graph_processes, group_log, plant_progress, script,
                      wait_until)

from imftc_common import contract as C
from imftc_common.bag import BagReader

N_SMOKE = 5000
TS_NS = 200_000
# the observers in processes of their own (a killed one takes nothing else with it)
SEPARATE = 'recorder+plant+fault_injector+ev+controller,observer_lo,observer_ekf'


def start(procs, tmp_path, *extra, realtime='0.1'):
    bag = tmp_path / 'run.mcap'
    env = dict(procs.env, IMFTC_PROGRESS_PERIOD='0.2')
    g = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                  '--observer', 'lo', '--out', bag, '--realtime', realtime,
                                  *extra], env=env)
    return g, bag, lambda: plant_progress(group_log(bag, 'plant'))


def kill_node(g, node):
    (pid,) = [p for p, nodes in graph_processes(g.pid).items() if nodes == [node]]
    os.kill(pid, signal.SIGKILL)


def estimate_frames(bag):
    dec = C.codec(C.ESTIMATE)
    stamps, frames = [], []
    for _t, _ty, stamp, data in BagReader(bag).messages([C.ESTIMATE.name]):
        stamps.append(stamp)
        frames.append(dec.decode(data)[2])
    return stamps, frames


def switch_checks(bag, tmp_path, what):
    """Every step once, one switch lo -> ekf; returns (k0, bump over the next 50 ms)."""
    from imftc_bringup.report import load_run
    stamps, frames = estimate_frames(bag)
    assert stamps == [k * TS_NS for k in range(N_SMOKE + 1)]        # every step exactly once
    k0 = frames.index('ekf')
    assert frames == ['lo'] * k0 + ['ekf'] * (N_SMOKE + 1 - k0)     # named by its maker
    assert BagReader(bag).counts() == {t.name: N_SMOKE + 1 for t in C.ALL_TOPICS}
    sim = tmp_path / 'sim_lo.mcap'
    subprocess.run(['python', '-m', 'imftc_bringup.sim', '--scenario', str(SMOKE),
                    '--observer', 'lo', '--out', str(sim), '--quiet'], check=True, timeout=300)
    run, lo = load_run(bag), load_run(sim)
    w = slice(k0, k0 + 250)
    bump = float(np.abs(run['omega'][w] - lo['omega'][w]).max())
    print(f'fail-over ({what}) at step {k0}: speed deviation over the next 50 ms '
          f'{bump:.4f} rad/s')
    assert bump < 0.5, f'speed deviation in the 50 ms after the fail-over: {bump:.4f} rad/s'
    return k0, bump


def test_failover_when_the_active_observers_process_is_killed(procs, tmp_path, bad_inputs):
    g, bag, progress = start(procs, tmp_path, '--placement', SEPARATE)
    wait_until(lambda: progress() > 0.5, 120, 'the run to reach t = 0.5 s')
    killed_at = round(progress() / 2e-4)
    kill_node(g, 'observer_lo')
    assert g.wait(timeout=120) == 0, g.text()
    assert re.search(r"node 'observer_lo' was killed by SIGKILL: .*failing over to observer_ekf",
                     g.text()), g.text()
    k0, bump = switch_checks(bag, tmp_path, 'SIGKILL')
    assert killed_at <= k0 <= killed_at + 200        # where the kill was (0.2 s of progress)
    text = group_log(bag, 'observer_ekf').read_text()
    assert f'taking over at step {k0} from its estimate of step' in text, text
    bad_inputs.add('signal', 'SIGKILL of the active observer\'s process (observers in processes '
                   'of their own)', f'run_graph names it and fails over; the standby takes over '
                   f'at the first step not published ({k0}), every step once, speed deviation '
                   f'{bump:.3f} rad/s over 50 ms; the run completes, exit 0')


def test_failover_when_the_active_observer_raises(procs, tmp_path, bad_inputs):
    # composed with every other node (the default placement): the failure must not stop them
    g, bag, _progress = start(procs, tmp_path, '--set', 'observer_lo:fail_at_step:=2600')
    assert g.wait(timeout=120) == 0, g.text()
    log = group_log(bag, 'observer_lo').read_text()
    assert 'injected failure at step 2600 (parameter fail_at_step): failing over to the ' \
           'standby from step 2600' in log, log
    assert 'active from step 2600 (hand-over from lo)' in log, log
    k0, bump = switch_checks(bag, tmp_path, 'raise')
    assert k0 == 2600
    bad_inputs.add('message', 'the active observer raises in its estimation (fault injected at '
                   'step 2600; all nodes in one process)', 'one error line naming it; it hands '
                   'over (last estimate, step 2600) and retires; the standby takes over at step '
                   f'2600, speed deviation {bump:.3f} rad/s over 50 ms; the run completes, exit 0')


def test_no_failover_stops_the_run_as_before(procs, tmp_path, bad_inputs):
    g, bag, progress = start(procs, tmp_path, '--placement', SEPARATE, '--no-failover')
    wait_until(lambda: progress() > 0.2, 120, 'the run to reach t = 0.2 s')
    kill_node(g, 'observer_lo')
    t0 = time.monotonic()
    rc = g.wait(timeout=30)
    dt = time.monotonic() - t0
    assert rc == 1 and dt < STOP_BOUND, g.text()
    assert "node 'observer_lo' was killed by SIGKILL" in g.text()
    assert 'failing over' not in g.text()
    _stamps, frames = estimate_frames(bag)
    assert set(frames) == {'lo'}
    bad_inputs.add('argument', 'run_graph.sh --no-failover, then SIGKILL of the active observer',
                   f'the run stops as without fail-over: names the node, exit 1 after {dt:.1f} s')


def test_both_observers_gone_stops_the_run(procs, tmp_path, bad_inputs):
    g, bag, progress = start(procs, tmp_path, '--placement', SEPARATE)
    wait_until(lambda: progress() > 0.2, 120, 'the run to reach t = 0.2 s')
    kill_node(g, 'observer_lo')
    wait_until(lambda: 'failing over' in g.text() or not g.alive(), 30, 'the fail-over')
    at = progress()
    wait_until(lambda: progress() > at + 0.05, 60, 'the run to go on after the fail-over')
    kill_node(g, 'observer_ekf')
    t0 = time.monotonic()
    rc = g.wait(timeout=30)
    dt = time.monotonic() - t0
    assert rc == 1 and dt < STOP_BOUND, g.text()
    assert "node 'observer_ekf' was killed by SIGKILL" in g.text().splitlines()[-1], g.text()
    stamps, frames = estimate_frames(bag)
    k0 = frames.index('ekf')
    assert stamps == [k * TS_NS for k in range(len(stamps))] and k0 > 0
    bad_inputs.add('signal', 'SIGKILL of the active observer, then of the standby that took over',
                   f'the first fails over, the second stops the run: names it, exit 1 after '
                   f'{dt:.1f} s, bag finalised with every step once up to the stop')
