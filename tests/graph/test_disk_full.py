"""Disk full while recording (issue 10, item 5): a 1 MiB tmpfs under the bag.

The bag (2.5 MB for the smoke run) cannot fit: the recorder must stop with one line naming the
file, run_graph must stop the graph, and the bag must be recoverable up to the last step written.
The process logs are elsewhere (run_graph --logs, as on a drive with a log partition), so that
the recorder's one line can be read whatever the bag's disk holds. The recorder runs in a
process of its own (--placement ...,recorder) so that the test can tell its processes apart.
"""
from __future__ import annotations

import subprocess

import pytest

from conftest import SMOKE, alive, graph_processes, script, wait_until

from bagcheck import read_with_all_readers, sim_steps
from imftc_common import contract as C
from imftc_common.bag import BagReader

TS_NS = 200_000


def _mount_tmpfs(path, size):
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                       capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here ({r.stderr.strip() or r.returncode}): the '
                    'disk-full test needs root and mount permission')


def _umount(path):
    subprocess.run(['umount', '-l', str(path)], capture_output=True, timeout=30)


def test_disk_full_while_recording(procs, tmp_path, bad_inputs):
    disk = tmp_path / 'disk'
    disk.mkdir()
    _mount_tmpfs(disk, '1m')
    logs = tmp_path / 'logs'
    try:
        bag = disk / 'run.mcap'
        g = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                      '--observer', 'ekf', '--out', bag, '--logs', logs,
                                      '--placement', 'plant+fault_injector+ev+controller+'
                                      'observer_lo+observer_ekf,recorder'])
        wait_until(lambda: graph_processes(g.pid) or not g.alive(), 60, 'the processes')
        held = graph_processes(g.pid)
        rc = g.wait(timeout=300)
        text = g.text()
        assert rc == 1, text
        # one line, naming the node, the file and the reason
        line = [ln for ln in text.splitlines() if "node 'recorder' exited" in ln]
        assert len(line) == 1, text
        assert str(bag) in line[0] and 'No space left on device' in line[0], line[0]
        rec_err = [ln for ln in (logs / 'recorder.log').read_text().splitlines()
                   if ln.startswith('recorder:')]
        assert len(rec_err) == 1 and 'write failed' in rec_err[0], rec_err
        assert not alive(list(held)), 'processes left running'
        # what the file holds: complete chunks only (the refused one was cut off)
        held = list(BagReader(bag, allow_truncated=True).messages())
        n_topics = len(C.ALL_TOPICS)
        per_step = {}
        for m in held:
            per_step[m[2]] = per_step.get(m[2], 0) + 1
        k_file = 0
        while per_step.get(k_file * TS_NS) == n_topics:
            k_file += 1
        assert k_file > 0
        fixed = tmp_path / 'fixed.mcap'       # off the full disk
        r = subprocess.run(['bash', script('bag_recover.sh'), str(bag), '--out', str(fixed)],
                           env=procs.env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert f'{k_file} complete steps' in r.stdout, r.stdout
        steps = sim_steps(SMOKE)
        got = [m for m in BagReader(fixed).messages() if m[2] < k_file * TS_NS]
        assert got == [(t.name, t.type_name, j * TS_NS, steps[j][i])
                       for j in range(k_file) for i, t in enumerate(C.ALL_TOPICS)]
        read_with_all_readers(fixed)
        print(f'disk full: {k_file} complete steps written before the 1 MiB disk filled; '
              f'recovered {k_file}')
    finally:
        _umount(disk)
    bad_inputs.add('file', 'output bag on a full disk (1 MiB tmpfs; the smoke bag is 2.5 MB)',
                   f'recorder: one line "{rec_err[0][:90]}..."; run_graph names the recorder '
                   f'and the file, stops every node, exit 1; bag_recover returns the {k_file} '
                   'complete steps written, equal to the simulator\'s')
