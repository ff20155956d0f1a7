"""Bad files, arguments and signals given to the project's commands: each gets a one-line answer
naming the problem and the documented exit code (issue 10, item 8: rows of docs/bad_inputs.md).

Messages are fuzzed in test_fuzz.py, cut bags in tests/unit/test_bag_recover.py, a killed recorder
in test_recover.py, a full disk in test_disk_full.py.
"""
from __future__ import annotations

import signal
import subprocess
import time

import pytest

from conftest import (SMOKE, STOP_BOUND, group_log, node_exe, plant_progress, script,
                      wait_until)

from imftc_common.bag import BagReader


def _scenario(tmp_path, name, old, new):
    text = SMOKE.read_text()
    assert old in text
    p = tmp_path / f'{name}.yaml'
    p.write_text(text.replace(old, new))
    return p


SCENARIO_FILES = [
    ('negative Ts', 'Ts: 2.0e-4', 'Ts: -1.0', 'scenario.Ts: must be > 0, got -1.0'),
    ('unknown key', 'seed: 7', 'seed: 7, bogus: 1', 'scenario.bogus: unknown key'),
    ('wrong type', 'duration: 1.0', 'duration: "long"',
     "scenario.duration: expected a number, got 'long'"),
    ('YAML syntax error', 'scenario: {', 'scenario: {[', 'not valid YAML at line'),
    ('empty file', None, '', 'top level: expected a mapping of sections'),
]


@pytest.mark.parametrize('what, old, new, message', SCENARIO_FILES,
                         ids=[c[0] for c in SCENARIO_FILES])
def test_malformed_scenario_file(what, old, new, message, procs, tmp_path, bad_inputs):
    if old is None:
        bad = tmp_path / 'empty.yaml'
        bad.write_text(new)
    else:
        bad = _scenario(tmp_path, 'bad', old, new)
    out = tmp_path / 'x.mcap'
    r = subprocess.run(['bash', script('sim.sh'), '--scenario', str(bad), '--observer', 'lo',
                        '--out', str(out), '--quiet'], env=procs.env, capture_output=True,
                       text=True, timeout=120)
    err = r.stderr.strip()
    assert r.returncode == 2 and message in err and len(err.splitlines()) == 1, err
    assert str(bad.name) in err and not out.exists()
    bad_inputs.add('file', f'scenario file: {what} (sim.sh; the nodes load it the same way)',
                   f'exit 2, one line: "{err}"')


def test_malformed_scenario_file_in_the_graph(procs, tmp_path, bad_inputs):
    bad = _scenario(tmp_path, 'bad', 'seed: 7', 'seed: 7, bogus: 1')
    r = subprocess.run(['bash', script('run_graph.sh'), '--scenario', str(bad), '--observer',
                        'lo', '--out', str(tmp_path / 'x.mcap')], env=procs.env,
                       capture_output=True, text=True, timeout=120)
    err = r.stderr.strip()
    # run_graph loads the scenario itself before it starts any node (the nodes load it the same
    # way): one line, exit 2, nothing started
    assert r.returncode == 2 and len(err.splitlines()) == 1, err
    assert 'scenario.bogus: unknown key' in err and not (tmp_path / 'x.logs').exists()
    bad_inputs.add('file', 'scenario file with an unknown key, given to run_graph.sh',
                   f'exit 2 before any node starts, one line: "{err}"')


TOOL_CASES = [
    ('replay.sh', ['/nonexistent.mcap'], 'no such file'),
    ('reobserve.sh', ['/nonexistent.mcap', '--observer', 'lo', '--out', 'OUT'], 'not found'),
    ('report.sh', ['/nonexistent.mcap', '--out', 'OUT'], 'no such file'),
    ('bag_recover.sh', ['/nonexistent.mcap'], 'no such file'),
    ('swap_observer.sh', ['ukf'], "unknown observer 'ukf'"),
    ('run_graph.sh', ['--scenario', 'SMOKE', '--observer', 'xyz', '--out', 'OUT'],
     "unknown observer 'xyz'"),
    ('run_graph.sh', ['--scenario', '/nonexistent.yaml', '--observer', 'lo', '--out', 'OUT'],
     'scenario file not found'),
    ('run_graph.sh', ['--scenario', 'SMOKE', '--observer', 'lo', '--out', 'OUT', '--realtime',
                      'fast'], "--realtime needs a number >= 0, got 'fast'"),
    ('run_graph.sh', ['--scenario', 'SMOKE', '--observer', 'lo', '--out', 'OUT', '--frob'],
     'unrecognized arguments: --frob'),
    ('run_graph.sh', ['--scenario', 'SMOKE', '--observer', 'lo', '--out', 'OUT',
                      '--placement', 'plant+lidar'], "unknown node 'lidar'"),
    ('sim.sh', ['--scenario', 'SMOKE', '--observer', 'ukf', '--out', 'OUT'],
     "unknown observer 'ukf'"),
]


@pytest.mark.parametrize('tool, args, message', TOOL_CASES,
                         ids=[f'{c[0]}:{c[2][:20]}' for c in TOOL_CASES])
def test_bad_arguments_of_the_commands(tool, args, message, procs, tmp_path, bad_inputs):
    out = tmp_path / 'out.mcap'
    args = [str(SMOKE) if a == 'SMOKE' else str(out) if a == 'OUT' else a for a in args]
    r = subprocess.run(['bash', script(tool)] + args, env=procs.env, capture_output=True,
                       text=True, timeout=120)
    err = r.stderr.strip()
    assert r.returncode == 2 and message in err, err
    assert len(err.splitlines()) <= 2, err      # the line (argparse: after its usage line)
    assert not out.exists()
    shown = ' '.join(a.replace(str(tmp_path), '.') for a in args)
    bad_inputs.add('argument', f'{tool} {shown}', f'exit 2: "{err.splitlines()[0]}"')


def test_node_parameter_of_the_wrong_type(procs, tmp_path, bad_inputs):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    stall_timeout: "soon"\n')
    r = subprocess.run([node_exe('imftc_plant', 'plant_node'), '--ros-args', '--params-file',
                        str(bad), '-p', f'scenario:={SMOKE}'], env=procs.env,
                       capture_output=True, text=True, timeout=60)
    err = r.stderr.strip()
    assert r.returncode == 2 and 'stall_timeout' in err and len(err.splitlines()) == 1, err
    bad_inputs.add('file', 'node parameter file with stall_timeout: "soon"',
                   f'exit 2, one line: "{err}"')


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_run_graph_stopped_by_a_signal_finalises_the_bag(sig, procs, tmp_path, bad_inputs):
    bag = tmp_path / 'run.mcap'
    env = dict(procs.env, IMFTC_PROGRESS_PERIOD='0.2')
    g = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                  '--observer', 'lo', '--out', bag, '--realtime', '0.2'],
                    env=env)
    wait_until(lambda: plant_progress(group_log(bag, 'plant')) > 0.1, 120,
               'the run to start')
    g.p.send_signal(sig)         # to run_graph's pid, as a service manager or kill(1) does
    t0 = time.monotonic()
    rc = g.wait(timeout=30)
    dt = time.monotonic() - t0
    assert rc == 130 and dt < STOP_BOUND, g.text()
    counts = BagReader(bag).counts()        # finalised: opens without allow_truncated
    k = min(counts.values())
    assert k > 0
    bad_inputs.add('signal', f'{sig.name} to run_graph.sh mid-run '
                   + '(its pid)',
                   f'"interrupted, stopping all nodes", exit 130 after {dt:.1f} s; the bag is '
                   f'finalised with every step received ({k} complete)')
