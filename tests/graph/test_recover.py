"""A recorder killed mid-run leaves a bag that bag_recover finalises (issue 10, item 3)."""
from __future__ import annotations

import os
import signal
import subprocess
import time

from conftest import (SMOKE, STOP_BOUND, graph_processes, group_log, plant_progress, script,
                      wait_until)

from bagcheck import read_with_all_readers, sim_steps
from imftc_common import contract as C
from imftc_common.bag import BagError, BagReader

N_SMOKE = 5000


def test_recorder_sigkill_then_bag_recover(procs, tmp_path, bad_inputs):
    bag = tmp_path / 'killed.mcap'
    env = dict(procs.env, IMFTC_PROGRESS_PERIOD='0.2')
    # paced (5 s for the 1 s scenario) so that the kill lands mid-run on a loaded machine
    g = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                  '--observer', 'ekf', '--out', bag, '--realtime', '0.2',
                                  '--placement', 'plant+fault_injector+ev+controller+'
                                  'observer_lo+observer_ekf,recorder'], env=env)
    wait_until(lambda: plant_progress(group_log(bag, 'plant')) > 0.5, 120,
               'the run to reach t = 0.5 s')
    published = round(plant_progress(group_log(bag, 'plant')) / 2e-4)   # steps the plant had published
    (pid,) = [p for p, nodes in graph_processes(g.pid).items() if nodes == ['recorder']]
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    rc = g.wait(timeout=30)
    # run_graph notices within 0.2 s, then stops the others (SIGINT, grace, SIGKILL)
    assert time.monotonic() - t0 < STOP_BOUND and rc != 0
    assert "node 'recorder' was killed by SIGKILL" in g.text(), g.text()
    try:
        BagReader(bag)
        raise AssertionError('the killed recorder left a finalised bag')
    except BagError as e:
        assert 'truncated' in str(e)
    fixed = tmp_path / 'fixed.mcap'
    r = subprocess.run(['bash', script('bag_recover.sh'), str(bag), '--out', str(fixed)],
                       env=procs.env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    k = int(r.stdout.split(' complete steps')[0].rsplit(' ', 1)[1])
    # every message of steps 0..k-1 is there and equals the simulator's, topic by topic
    steps = sim_steps(SMOKE)
    got = [m for m in BagReader(fixed).messages() if m[2] < k * 200_000]
    want = [(t.name, t.type_name, j * 200_000, steps[j][i])
            for j in range(k) for i, t in enumerate(C.ALL_TOPICS)]
    assert got == want
    assert len(read_with_all_readers(fixed)) >= k * len(C.ALL_TOPICS)
    share = k / published
    print(f'recorder SIGKILL at >= {published} published steps: {k} complete steps recovered '
          f'({100 * share:.0f} %)')
    # Lost: the chunk in the recorder's memory (768 KiB uncompressed, ~530 steps of this bag)
    # and what it had not yet received (it runs behind the plant: 150-850 steps measured on the
    # loaded machine). What the file holds complete is all recovered:
    held = list(BagReader(bag, allow_truncated=True).messages())
    per = {}
    for m in held:
        per[m[2]] = per.get(m[2], 0) + 1
    k_file = 0
    while per.get(k_file * 200_000) == len(C.ALL_TOPICS):
        k_file += 1
    assert k == k_file > 0
    bad_inputs.add('signal', 'SIGKILL of the recorder\'s process mid-run (smoke run, '
                   f'{published} steps published)',
                   'run_graph: one line naming the recorder (killed by SIGKILL), all nodes stopped, exit '
                   f'1; the bag is unreadable until bag_recover, which returns {k} complete '
                   'steps equal to the simulator\'s and opens in rosbags/mcap/mcap-ros2')
