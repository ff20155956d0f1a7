"""The third observer, the rotor-flux MRAS (imftc_observers.mras), through the registry only:
the graph equals the simulator, re-observation gives the bag back, and it swaps in and out at
runtime (issue 11: an observer added in at most three files, the tools taking it unchanged)."""
from __future__ import annotations

import re
import subprocess

import numpy as np

from conftest import SMOKE, script, wait_until
from test_graph import N_SMOKE, run_sim, slow_graph

from imftc_common import contract as C
from imftc_common.bag import BagReader


def test_mras_graph_equals_simulator_and_reobserves_to_the_same_bag(procs, tmp_path):
    bag = tmp_path / 'graph.mcap'
    g = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                  '--observer', 'mras', '--out', bag, '--quiet'])
    assert g.wait(timeout=300) == 0, g.text()
    # same stages, same inputs, same order, exact codec: the same bytes (as for LO and EKF)
    assert bag.read_bytes() == run_sim(tmp_path, 'mras').read_bytes()
    dec = C.codec(C.ESTIMATE)
    assert {dec.decode(m[3])[2] for m in BagReader(bag).messages([C.ESTIMATE.name])} == {'mras'}
    same = tmp_path / 're_mras.mcap'
    r = subprocess.run(['bash', script('reobserve.sh'), str(bag), '--observer', 'mras',
                        '--out', str(same)], env=procs.env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert same.read_bytes() == bag.read_bytes()       # bitwise


def test_swap_lo_to_mras_and_back(procs, tmp_path):
    from imftc_bringup.report import load_run
    g, bag, progress = slow_graph(procs, tmp_path, observer='lo', realtime='0.05')
    swaps = []
    # Both swaps early in the ramp (paced at 1/20 of real time so that they land near the
    # target), before the smoke scenario's sensor fault at 0.7 s: the check below compares each
    # swap with the simulator run of the observer active before it, which stops being a
    # counterfactual once the fault has been handled differently by the two observers.
    for at, old, new in ((0.2, 'lo', 'mras'), (0.3, 'mras', 'lo')):
        wait_until(lambda: progress() > at or not g.alive(), 120, f'the run to reach t = {at} s')
        assert g.alive(), g.text()
        sw = subprocess.run(['bash', script('swap_observer.sh'), new, '--timeout', '30'],
                            env=procs.env, capture_output=True, text=True, timeout=60)
        assert sw.returncode == 0, sw.stderr
        swaps.append((int(re.search(rf'{old} -> {new} at step (\d+)', sw.stdout).group(1)),
                      old, new))
    assert g.wait(timeout=300) == 0, g.text()
    (k1, _, _), (k2, _, _) = swaps
    assert k1 < k2
    stamps, frames = [], []
    dec = C.codec(C.ESTIMATE)
    for _t, _ty, stamp, data in BagReader(bag).messages([C.ESTIMATE.name]):
        stamps.append(stamp)
        frames.append(dec.decode(data)[2])
    assert stamps == [k * 200_000 for k in range(N_SMOKE + 1)]      # every step exactly once
    assert frames == ['lo'] * k1 + ['mras'] * (k2 - k1) + ['lo'] * (N_SMOKE + 1 - k2)
    run = load_run(bag)
    ref = {o: load_run(run_sim(tmp_path, o)) for o in ('lo', 'mras')}
    # the check windows: 50 ms after each swap, cut so that none reaches the next swap or the
    # fault at 0.7 s (step 3500): on a loaded machine the swap tool's start-up delays the second
    # swap, and the windows must stay counterfactual; at least 10 ms (50 steps) each
    ends = (min(k1 + 250, k2), min(k2 + 250, 3500))
    assert all(e - k >= 50 for e, (k, _, _) in zip(ends, swaps)), (swaps, ends)
    bumps = []
    for (k, old, _new), end in zip(swaps, ends):
        # Bumpless, as the LO -> EKF swap of test_graph.py: the speed change over the 50 ms
        # after the swap within 0.5 rad/s of the change of the simulator run with the observer
        # active before it (the offset at the swap removed: after the first swap the run
        # follows neither simulator run exactly). The new observer starts from the old one's
        # estimate (MRASObserver.reset: flux and speed, its integrator on that speed).
        w = slice(k, end)
        d = run['omega'][w] - ref[old]['omega'][w]
        bumps.append(float(np.abs(d - d[0]).max()))
    print('swaps at steps', swaps, 'speed-change deviation over 50 ms:', bumps)
    assert max(bumps) < 0.5, bumps
    # and tracking after each swap no worse than either observer alone over the same window
    # (10 % + 0.05 rad/s for the different noise realisation, as in test_graph.py)
    for (k, _old, _new), end in zip(swaps, ends):
        w = slice(k, end)

        def track(r):
            return float(np.abs(r['omega_ref'][w] - r['omega'][w]).max())
        bound = 1.1 * max(track(ref['lo']), track(ref['mras'])) + 0.05
        assert track(run) < bound, (k, track(run), bound)
