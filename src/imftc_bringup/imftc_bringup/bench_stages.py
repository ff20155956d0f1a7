"""Per-step cost of one stage (EV, observer) on the inputs of a real closed-loop run.

Not in the paper (performance check of issue 9 item 5). The monolithic simulator is run once
for ``--steps`` steps of the scenario (paper.yaml by default) with a tap that keeps every
stage input; then a FRESH stage is fed those inputs in order (the stages are stateful), and
the time per step is reported, best and median of ``--repeat`` runs:

    <stage> step:   stage.step(...) as the nodes and sim.py call it (tuples of floats)
    <stage> kernel: stage.jit_step(..., *stage.jit_args) on the same inputs pre-packed as
                    float64 arrays (the fused loop's calling convention, kernels.md);
                    the figure includes the Python-side call overhead of a numba dispatch

Stages: ``ev``, ``lo``, ``ekf`` (the observer stage with that observer), ``mras``.

    python -m imftc_bringup.bench_stages [--scenario FILE] [--steps N] [--repeat R]
                                         [--stages ev,lo,ekf] [--cpu]

``--cpu`` times with this process's CPU time (on a machine shared with other jobs the wall
clock measures the scheduler as much as the stage).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

STAGES = ('ev', 'lo', 'ekf', 'mras')


def record_inputs(scn, observer: str, n_steps: int):
    """The stage inputs of a closed-loop run: per step k, (state, meas, volt(k-1), ftc(k-1))."""
    from imftc_bringup.sim import simulate
    from imftc_common import contract as C
    rows = []
    prev = {'volt': (0.0,) * len(C.VOLTAGE.fields), 'ftc': (0.0,) * len(C.FTC.fields)}

    def tap(k, v):
        rows.append((v[C.MOTOR_STATE.name], v[C.CURRENT_MEASURED.name], prev['volt'],
                     prev['ftc']))
        prev['volt'], prev['ftc'] = v[C.VOLTAGE.name], v[C.FTC.name]

    simulate(scn, observer, True, sink=None, n_steps=n_steps - 1, tap=tap)
    return rows


CLOCK = [time.perf_counter]      # --cpu: time.process_time


def _times(fn, repeat):
    clock = CLOCK[0]
    out = []
    for _ in range(repeat):
        t0 = clock()
        n = fn()
        out.append((clock() - t0) / n)
    return min(out), statistics.median(out)


def bench_ev(scn, rows, repeat):
    from imftc_common import contract as C
    from imftc_ev.stages import EVStage

    def py():
        st = EVStage(scn)
        for k, r in enumerate(rows):
            st.step(k, r[0])
        return len(rows)
    res = [('ev step', _times(py, repeat))]
    if getattr(EVStage(scn), 'jit_step', None) is not None:
        states = [np.array(r[0], dtype=float) for r in rows]
        load = np.zeros(len(C.LOAD_TORQUE.fields))
        ev = np.zeros(len(C.EV_STATE.fields))
        ref = np.zeros(len(C.REFERENCE.fields))

        def jit():
            st = EVStage(scn)
            f, a = st.jit_step, st.jit_args
            for k, s in enumerate(states):
                f(k, s, load, ev, ref, *a)
            return len(states)
        res.append(('ev kernel', _times(jit, repeat)))
    return res


def bench_observer(scn, name, rows, repeat):
    from imftc_common import contract as C
    from imftc_observers.stages import ObserverStage

    def py():
        st = ObserverStage(scn, name)
        for r in rows:
            st.step(r[1], r[2], r[3])
        return len(rows)
    res = [(f'{name} step', _times(py, repeat))]
    if getattr(ObserverStage(scn, name), 'jit_step', None) is not None:
        arr = [tuple(np.array(v, dtype=float) for v in r[1:]) for r in rows]
        est = np.zeros(len(C.ESTIMATE.fields))

        def jit():
            st = ObserverStage(scn, name)
            f, a = st.jit_step, st.jit_args
            for m, v, fc in arr:
                f(m, v, fc, est, *a)
            return len(arr)
        res.append((f'{name} kernel', _times(jit, repeat)))
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench_stages', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default=None, help='scenario YAML (default: paper.yaml)')
    ap.add_argument('--steps', type=int, default=20000, help='steps of recorded inputs')
    ap.add_argument('--repeat', type=int, default=3, help='best and median of R runs')
    ap.add_argument('--stages', default='ev,lo,ekf', help=f'comma list of {STAGES}')
    ap.add_argument('--cpu', action='store_true',
                    help='time with the process CPU time (loaded machine) instead of wall time')
    a = ap.parse_args(argv)
    CLOCK[0] = time.process_time if a.cpu else time.perf_counter
    stages = [s for s in a.stages.split(',') if s]
    bad = [s for s in stages if s not in STAGES]
    if bad:
        print(f'bench_stages: --stages: unknown {bad} (expected some of {STAGES})',
              file=sys.stderr)
        return 2
    if a.steps < 1 or a.repeat < 1:
        print('bench_stages: --steps and --repeat must be >= 1', file=sys.stderr)
        return 2
    from imftc_bringup.scenario import load_for
    scn = load_for('bench_stages', a.scenario, 'paper.yaml')
    if scn is None:
        return 2
    n = min(a.steps, scn.run.n_steps + 1)
    rows_by_obs = {}
    for s in stages:
        obs = 'ekf' if s == 'ev' else s
        if obs not in rows_by_obs:
            rows_by_obs[obs] = record_inputs(scn, obs, n)
        rows = rows_by_obs[obs]
        res = bench_ev(scn, rows, a.repeat) if s == 'ev' else bench_observer(scn, s, rows,
                                                                             a.repeat)
        for label, (best, med) in res:
            print(f'{label}: best {best * 1e6:.2f} us, median {med * 1e6:.2f} us per step '
                  f'({n} steps, {a.repeat} runs)', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
