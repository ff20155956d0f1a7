"""Campaigns (issue: campaigns on Dask): reproducible tables, resumable, failures as rows, bad
specs refused before any run. Runs the tiny campaign on an embedded LocalCluster."""
from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

from imftc_bringup import campaign as K

ROOT = pathlib.Path(__file__).resolve().parents[2]
TINY = ROOT / 'ros_ws' / 'campaigns' / 'tiny.yaml'


def table_without_wall(path):
    t = pq.read_table(path)
    return t.drop_columns(['wall_s']).to_pylist()


def run_cli(out, *extra, timeout=300):
    return subprocess.run([sys.executable, '-m', 'imftc_bringup.campaign', '--spec', str(TINY),
                           '--out', str(out), *extra], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp('camp') / 'ref'
    r = run_cli(out, '--workers', '2')
    assert r.returncode == 0, r.stderr
    return out


def test_campaign_table_has_a_row_per_run_with_axes_metrics_and_status(reference):
    rows = pq.read_table(reference / 'results.parquet').to_pylist()
    assert len(rows) == 4 * 6                       # 4 points x (2 twins + 2 obs x 2 FTC)
    assert {r['status'] for r in rows} == {'ok'}
    r = next(x for x in rows if x['point'] == 3 and x['observer'] == 'ekf' and x['ftc']
             and not x['twin'])
    assert r['axis:Rs_Rr_factor'] == 1.3 and r['axis:fault_hz'] == 25.0
    # the metrics of report.py, the fault-induced deviation against the twin, the wall time
    for k in ('speed_track_rmse_post', 'speed_est_rmse_pre', 'detection_delay', 'false_alarm',
              'fault_dev_rmse', 'wall_s'):
        assert k in r
    assert 0 < r['fault_dev_rmse'] < 5.0           # the fault moves the speed, it is bounded
    assert r['detection_delay'] is not None and r['detection_delay'] < 0.05
    twin = next(x for x in rows if x['point'] == 3 and x['observer'] == 'ekf' and x['twin'])
    assert twin['false_alarm'] is False and twin['fault_time'] is None
    md = (reference / 'report' / 'report.md').read_text()
    assert '## EKF-FTC against LO-FTC' in md and '95 % CI' in md
    assert 'scripts/sim.sh --scenario' in md
    assert (reference / 'report' / 'fig_failures.png').stat().st_size > 1000


def test_same_campaign_again_and_one_worker_give_the_same_table(reference, tmp_path):
    r = run_cli(tmp_path / 'one', '--workers', '1', '--no-report')
    assert r.returncode == 0, r.stderr
    assert table_without_wall(tmp_path / 'one' / 'results.parquet') == \
        table_without_wall(reference / 'results.parquet')


def test_killed_campaign_resumes_without_redoing_finished_runs(reference, tmp_path):
    out = tmp_path / 'killed'
    p = subprocess.Popen([sys.executable, '-m', 'imftc_bringup.campaign', '--spec', str(TINY),
                          '--out', str(out), '--workers', '1', '--no-report'],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while len(list((out / 'runs').glob('*.json'))) < 8:   # a third of the runs
            assert p.poll() is None, 'campaign ended before it could be killed'
            assert time.monotonic() < deadline, 'no progress'
            time.sleep(0.05)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
    done = {f.name: f.stat().st_mtime_ns for f in (out / 'runs').glob('*.json')}
    assert 8 <= len(done) < 24
    r = run_cli(out, '--workers', '2', '--no-report')
    assert r.returncode == 0, r.stderr
    after = {f.name: f.stat().st_mtime_ns for f in (out / 'runs').glob('*.json')}
    assert len(after) == 24
    assert all(after[n] == t for n, t in done.items()), 'a finished run was redone'
    assert table_without_wall(out / 'results.parquet') == \
        table_without_wall(reference / 'results.parquet')


def test_a_failing_run_is_a_row_not_a_lost_campaign(tmp_path):
    spec = K.Spec(TINY)
    (task,) = [t for t in spec.tasks() if t['point'] == 0 and t['observer'] == 'lo'
               and t['ftc'] and not t['twin']]
    bad = dict(task, scenario=dict(task['scenario'], motor={'Rs': -1.0}))
    row = K.run_task(bad, str(tmp_path))
    assert row['status'] == 'rejected' and 'motor.Rs' in row['message']
    broken = dict(task, observer='ukf')          # the simulator itself raises
    row = K.run_task(broken, str(tmp_path))
    assert row['status'] == 'error' and 'ukf' in row['message']


def spec_file(tmp_path, text):
    f = tmp_path / 'spec.yaml'
    f.write_text(text.replace('BASE', str(ROOT / 'ros_ws' / 'scenarios' / 'smoke.yaml')))
    return f


@pytest.mark.parametrize('text, message', [
    ('campaign: {base: BASE, colour: red}\naxes: []\n', 'campaign.colour: unknown key'),
    ('campaign: {base: BASE}\naxes: [{key: scenario.seed, values: []}]\n', 'empty axis'),
    ('campaign: {base: BASE}\naxes: [{key: motor.Rs, values: [1.0, -2.0]}]\n',
     'point 1 (motor.Rs=-2.0) rejected by the scenario schema'),
    ('campaign: {base: BASE}\naxes: [{key: motor.Rz, values: [1.0]}]\n', 'motor.Rz'),
    ('campaign: {base: BASE}\naxes: [{key: "faults.sensor[9].std", values: [1.0]}]\n',
     'no list item [9]'),
    ('campaign: {base: /nope.yaml}\naxes: []\n', 'scenario file not found'),
    ('campaign: {base: BASE}\naxes: [{key: scenario.seed, values: [1, 2], names: [a]}]\n',
     'names: one distinct name per value'),
    ('campaign: {base: BASE, sampling: grid}\naxes: [{key: scenario.seed, range: [1, 2]}]\n',
     'for random sampling only'),
])
def test_bad_specs_are_one_line_errors_before_any_run(tmp_path, text, message):
    r = subprocess.run([sys.executable, '-m', 'imftc_bringup.campaign', '--spec',
                        str(spec_file(tmp_path, text)), '--out', str(tmp_path / 'o')],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / 'o').exists()


def test_a_scheduler_that_does_not_answer_is_named(tmp_path):
    import socket
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    port = s.getsockname()[1]
    s.close()                          # nothing listens there now
    r = run_cli(tmp_path / 'o', '--scheduler', f'tcp://127.0.0.1:{port}', timeout=120)
    assert r.returncode == 2, r.stderr
    assert f'tcp://127.0.0.1:{port}' in r.stderr and 'no Dask scheduler' in r.stderr
    assert not (tmp_path / 'o' / 'runs').exists() or not list((tmp_path / 'o' / 'runs').iterdir())


def test_random_sampling_draws_distinct_conditions_reproducibly(tmp_path):
    text = ('campaign: {base: BASE, sampling: random, samples: 12, seed: 5}\n'
            'axes:\n  - {key: scenario.seed, values: [1, 2, 3, 4]}\n'
            '  - {key: parameter_change.Rs_factor, values: [0.7, 1.0, 1.5, 2.0]}\n')
    spec = K.Spec(spec_file(tmp_path, text))
    pts = [tuple(p) for p in spec.points]
    assert len(set(pts)) == 12                        # of the 16 conditions, none twice
    assert pts == [tuple(p) for p in K.Spec(spec_file(tmp_path, text)).points]
    too_many = text.replace('samples: 12', 'samples: 17')
    with pytest.raises(K.SpecError, match='17 distinct conditions asked, the axes have 16'):
        K.Spec(spec_file(tmp_path, too_many))
