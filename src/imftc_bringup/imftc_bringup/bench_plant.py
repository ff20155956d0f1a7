"""Per-step cost of the plant and fault-injector stages, Python API and kernels.

Not in the paper (performance check, issue 9 item 5). The inputs are those of a recorded
closed-loop run (``simulate(..., tap=)``, LO with FTC; default robust_base.yaml: noise on the
three phase sensors from 0 s, the harmonic sensor fault from 3 s, Rs/Rr x1.5 from 4 s), replayed
into fresh stages, so every figure is the cost of a real trajectory:

    PlantStage.state_values+advance   the Python API (what sim.py and the plant node call)
    InjectorStage.step                the Python API, from --from-k (after the fault onset)
    plant jit_state+jit_advance       the bare kernels called from Python on value arrays
    injector jit_step                 the bare kernel (+ event loop) called from Python
    ... in a compiled loop            the kernels called from an njit loop, as the fused
                                      closed loop calls them (the figure that counts there)

Each figure is microseconds per step, best and median of ``--repeat`` runs; ``--cpu`` times
with this process's CPU time instead of the wall clock (on a shared machine the wall clock
measures the scheduler as much as the code). The replayed plant
is checked against the recorded state (bitwise) at the end of each run. With code that has no
stage kernels (``jit_advance`` missing) only the Python API lines are printed, so the same
script measures before and after.

    scripts/bench_plant.sh [--scenario FILE] [--steps N] [--from-k K] [--repeat R] [--cpu]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np



def _record(scn, n):
    from imftc_bringup.sim import simulate
    from imftc_common import contract as C
    rec = {}

    def tap(k, v):
        rec[k] = (v[C.MOTOR_STATE.name], v[C.VOLTAGE.name], v[C.LOAD_TORQUE.name])

    simulate(scn, 'lo', True, sink=None, n_steps=n, tap=tap)
    return [rec[k] for k in range(n + 1)]


def benches(scn, n, k0, clock=time.perf_counter):
    """(name, fn) pairs; fn() runs once and returns seconds per step."""
    from imftc_common import contract as C
    from imftc_plant.stages import InjectorStage, PlantStage
    rec = _record(scn, n)
    states = [r[0] for r in rec]
    ix_v, ix_l = C.VOLTAGE.idx, C.LOAD_TORQUE.idx
    inputs = [(v[ix_v.u_alpha], v[ix_v.u_beta], lo[ix_l.T_L]) for _, v, lo in rec]
    V = np.array([r[1] for r in rec], dtype=float)
    L = np.array([r[2] for r in rec], dtype=float)
    S = np.array(states, dtype=float)
    n_state = len(C.MOTOR_STATE.fields)

    def plant_py():
        p = PlantStage(scn)
        t0 = clock()
        for k in range(n):
            p.state_values()
            u_a, u_b, T_L = inputs[k]
            p.advance(k, u_a, u_b, T_L)
        dt = clock() - t0
        assert p.state_values() == states[n], 'replayed plant left the recorded trajectory'
        return dt / n

    def warm_injector():
        s = InjectorStage(scn)
        for k in range(k0):          # the noise stream and fault state up to k0 (untimed)
            s.step(k, states[k])
        return s

    def inj_py():
        s = warm_injector()
        t0 = clock()
        for k in range(k0, n + 1):
            s.step(k, states[k])
        return (clock() - t0) / (n + 1 - k0)

    out = [('PlantStage.state_values+advance', plant_py), ('InjectorStage.step', inj_py)]
    if not hasattr(PlantStage, 'jit_state') and not hasattr(PlantStage(scn), 'jit_state'):
        return out

    def plant_jit():
        p = PlantStage(scn)
        js, ja, args = p.jit_state, p.jit_advance, p.jit_args
        x = np.empty(n_state)
        t0 = clock()
        for k in range(n):
            js(x, *args)
            ja(k, V[k], L[k], *args)
        dt = clock() - t0
        js(x, *args)
        assert tuple(x.tolist()) == states[n], 'replayed plant left the recorded trajectory'
        return dt / n

    def inj_jit():
        s = warm_injector()
        f, args, ev = s.jit_step, s.jit_args, s.event
        m = np.empty(len(C.CURRENT_MEASURED.fields))
        tr = np.empty(len(C.FAULT_TRUTH.fields))
        t0 = clock()
        for k in range(k0, n + 1):
            code = f(k, S[k], m, tr, *args)
            while code:
                ev(code)
                code = f(k, S[k], m, tr, *args)
        return (clock() - t0) / (n + 1 - k0)

    plant_loop, inj_loop = _compiled_loops(PlantStage(scn), InjectorStage(scn))

    def plant_fused():
        p = PlantStage(scn)
        x = np.empty(n_state)
        plant_loop(1, V, L, x, *PlantStage(scn).jit_args)      # compiled before timing
        t0 = clock()
        plant_loop(n, V, L, x, *p.jit_args)
        dt = clock() - t0
        p.jit_state(x, *p.jit_args)
        assert tuple(x.tolist()) == states[n], 'replayed plant left the recorded trajectory'
        return dt / n

    def inj_fused():
        m = np.empty(len(C.CURRENT_MEASURED.fields))
        tr = np.empty(len(C.FAULT_TRUTH.fields))
        inj_loop(0, 1, S, m, tr, *InjectorStage(scn).jit_args)  # compiled before timing
        s = warm_injector()
        t0 = clock()
        k = k0
        while k < n + 1:
            k, code = inj_loop(k, n + 1, S, m, tr, *s.jit_args)
            if code:
                s.event(code)
        return (clock() - t0) / (n + 1 - k0)

    return out + [('plant jit_state+jit_advance (bare, from Python)', plant_jit),
                  ('injector jit_step (bare, from Python)', inj_jit),
                  ('plant kernels in a compiled loop', plant_fused),
                  ('injector kernel in a compiled loop', inj_fused)]


def _compiled_loops(plant, inj):
    """njit loops over the stages' kernels (taken from the stage objects, as the fused loop
    takes them); the injector loop returns to Python at an event."""
    from imftc_common.jit import njit
    js, ja, step = plant.jit_state, plant.jit_advance, inj.jit_step

    @njit
    def plant_loop(n, volts, loads, out, *args):
        for k in range(n):
            js(out, *args)
            ja(k, volts[k], loads[k], *args)

    @njit
    def inj_loop(k0, k1, states, meas, truth, *args):
        for k in range(k0, k1):
            code = step(k, states[k], meas, truth, *args)
            if code != 0:
                return k, code
        return k1, 0

    return plant_loop, inj_loop


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench_plant.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default=None, help='scenario YAML (default: robust_base.yaml)')
    ap.add_argument('--steps', type=int, default=20000, help='steps replayed (from k = 0)')
    ap.add_argument('--from-k', type=int, default=15000,
                    help='the injector is timed from this step on (default: after the fault)')
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--cpu', action='store_true', help='time with the process CPU time')
    a = ap.parse_args(argv)
    from imftc_bringup.scenario import load_for
    scn = load_for('bench_plant', a.scenario, 'robust_base.yaml')
    if scn is None:
        return 2
    n = min(a.steps, scn.run.n_steps)
    if not (n >= 1 and 0 <= a.from_k < n and a.repeat >= 1):
        print('bench_plant: need 1 <= --steps, 0 <= --from-k < steps, --repeat >= 1',
              file=sys.stderr)
        return 2
    clock = time.process_time if a.cpu else time.perf_counter
    for name, fn in benches(scn, n, a.from_k, clock):
        ts = [fn() * 1e6 for _ in range(a.repeat)]
        print(f'{name}: best {min(ts):.3f} us/step, median {statistics.median(ts):.3f} '
              f'(runs {" ".join(f"{t:.3f}" for t in ts)})', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
