"""Per-step cost of one stage (EV, observer, controller) on the inputs of a real closed-loop run.

Not in the paper (performance check of issue 9 item 5). The monolithic simulator is run once
for ``--steps`` steps of the scenario (paper.yaml by default) with a tap that keeps every
stage input; then a FRESH stage is fed those inputs in order (the stages are stateful), and
the time per step is reported, best and median of ``--repeat`` runs:

    <stage> step:   stage.step(...) as the nodes and sim.py call it (tuples of floats)
    <stage> kernel: stage.jit_step(..., *stage.jit_args) on the same inputs pre-packed as
                    float64 arrays (the fused loop's calling convention, kernels.md);
                    the figure includes the Python-side call overhead of a numba dispatch

Stages: ``ev``, ``lo``, ``ekf`` (the observer stage with that observer), ``mras``,
``controller`` (FTC + IOLC, on the inputs of a run with the LO; its events are run as the node
runs them).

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

STAGES = ('ev', 'lo', 'ekf', 'mras', 'controller')


def record_inputs(scn, observer: str, n_steps: int):
    """The stage inputs of a closed-loop run: per step k, (state, meas, volt(k-1), ftc(k-1),
    estimate, reference)."""
    from imftc_bringup.sim import simulate
    from imftc_common import contract as C
    rows = []
    prev = {'volt': (0.0,) * len(C.VOLTAGE.fields), 'ftc': (0.0,) * len(C.FTC.fields)}

    def tap(k, v):
        rows.append((v[C.MOTOR_STATE.name], v[C.CURRENT_MEASURED.name], prev['volt'],
                     prev['ftc'], v[C.ESTIMATE.name], v[C.REFERENCE.name]))
        prev['volt'], prev['ftc'] = v[C.VOLTAGE.name], v[C.FTC.name]

    simulate(scn, observer, True, sink=None, n_steps=n_steps - 1, tap=tap)
    return rows


CLOCK = [time.perf_counter]      # --cpu: time.process_time


def _times(fn, repeat, make):
    """Best and median seconds per step of fn(stage) on a fresh stage make() (built untimed:
    the controller's construction solves the FTC's Riccati equation)."""
    clock = CLOCK[0]
    out = []
    for _ in range(repeat):
        st = make()
        t0 = clock()
        n = fn(st)
        out.append((clock() - t0) / n)
    return min(out), statistics.median(out)


def bench_ev(scn, rows, repeat):
    from imftc_common import contract as C
    from imftc_ev.stages import EVStage

    def py(st):
        for k, r in enumerate(rows):
            st.step(k, r[0])
        return len(rows)
    make = lambda: EVStage(scn)  # noqa: E731
    res = [('ev step', _times(py, repeat, make))]
    if getattr(EVStage(scn), 'jit_step', None) is not None:
        states = [np.array(r[0], dtype=float) for r in rows]
        load = np.zeros(len(C.LOAD_TORQUE.fields))
        ev = np.zeros(len(C.EV_STATE.fields))
        ref = np.zeros(len(C.REFERENCE.fields))

        def jit(st):
            f, a = st.jit_step, st.jit_args
            for k, s in enumerate(states):
                f(k, s, load, ev, ref, *a)
            return len(states)
        res.append(('ev kernel', _times(jit, repeat, make)))
    return res


def bench_observer(scn, name, rows, repeat):
    from imftc_common import contract as C
    from imftc_observers.stages import ObserverStage

    def py(st):
        for r in rows:
            st.step(r[1], r[2], r[3])
        return len(rows)
    make = lambda: ObserverStage(scn, name)  # noqa: E731
    res = [(f'{name} step', _times(py, repeat, make))]
    if getattr(ObserverStage(scn, name), 'jit_step', None) is not None:
        arr = [tuple(np.array(v, dtype=float) for v in r[1:4]) for r in rows]
        est = np.zeros(len(C.ESTIMATE.fields))

        def jit(st):
            f, a = st.jit_step, st.jit_args
            for m, v, fc in arr:
                f(m, v, fc, est, *a)
            return len(arr)
        res.append((f'{name} kernel', _times(jit, repeat, make)))
    return res


def bench_controller(scn, rows, repeat):
    from imftc_common import contract as C
    from imftc_control.stages import ControllerStage

    def py(st):
        for r in rows:
            st.step(r[4], r[1], r[5])
        return len(rows)
    make = lambda: ControllerStage(scn)  # noqa: E731
    res = [('controller step', _times(py, repeat, make))]
    if getattr(ControllerStage(scn), 'jit_step', None) is not None:
        arr = [tuple(np.array(v, dtype=float) for v in (r[4], r[1], r[5])) for r in rows]
        volt = np.zeros(len(C.VOLTAGE.fields))
        ftc = np.zeros(len(C.FTC.fields))

        def jit(st):
            f, a = st.jit_step, st.jit_args
            for e, m, ref in arr:
                code = f(e, m, ref, volt, ftc, *a)
                while code:
                    st.event(code)
                    code = f(e, m, ref, volt, ftc, *a)
            return len(arr)
        res.append(('controller kernel', _times(jit, repeat, make)))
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
        obs = {'ev': 'ekf', 'controller': 'lo'}.get(s, s)
        if obs not in rows_by_obs:
            rows_by_obs[obs] = record_inputs(scn, obs, n)
        rows = rows_by_obs[obs]
        if s == 'ev':
            res = bench_ev(scn, rows, a.repeat)
        elif s == 'controller':
            res = bench_controller(scn, rows, a.repeat)
        else:
            res = bench_observer(scn, s, rows, a.repeat)
        for label, (best, med) in res:
            print(f'{label}: best {best * 1e6:.2f} us, median {med * 1e6:.2f} us per step '
                  f'({n} steps, {a.repeat} runs)', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
