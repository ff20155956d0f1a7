"""Throughput of the numerical core: closed-loop steps per second of the monolithic simulator.

Not in the paper (performance check of docs/CONVENTIONS.md: the whole closed loop >= 20k
steps/s). Three loops on the paper scenario, without recording (``simulate(sink=None)``):

    plant alone: the plant stage (eq. 1-5, RK4) driven by a 311 V / 50 Hz voltage, no load
    lo loop:     imftc_bringup.sim.simulate(scn, 'lo', ftc on)  (plant, EV, injector, LO, IOLC+FTC)
    ekf loop:    imftc_bringup.sim.simulate(scn, 'ekf', ftc on)

Each loop runs ``--seconds`` of simulated time (default 2.5 s = 12 500 steps at Ts = 200 us),
best of ``--repeat`` (default 3). The constant set-up cost (stage construction, e.g. the FTC's
steady-state Kalman gain) is measured with a 1-step run and subtracted, so N steps/s is the
per-step rate of the loop. ``--profile`` adds a cProfile of one EKF loop (top functions by own
time) on stderr. ``--cpu`` times with this process's CPU time instead of the wall clock: on a
machine shared with other jobs the wall clock measures the scheduler as much as the loop (the
loops are single-threaded, so CPU time is their cost on one core).

    scripts/bench_core.sh [--scenario FILE] [--seconds S] [--repeat R] [--cpu] [--profile]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

DEFAULT_SCENARIO = os.path.join('ros_ws', 'scenarios', 'paper.yaml')


def _plant_loop(scn, n_steps: int) -> None:
    from imftc_plant.stages import PlantStage
    plant = PlantStage(scn)
    w = 2.0 * math.pi * 50.0 * scn.run.Ts
    cos, sin = math.cos, math.sin
    for k in range(n_steps + 1):
        plant.state_values()
        if k < n_steps:
            plant.advance(k, 311.0 * cos(w * k), 311.0 * sin(w * k), 0.0)


def _timed(fn, repeat: int, clock=time.perf_counter) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def rate(fn_steps, n_steps: int, repeat: int, clock=time.perf_counter) -> float:
    """Steps per second of fn_steps(n) with the fixed cost of fn_steps(0) removed."""
    setup = _timed(lambda: fn_steps(0), repeat, clock)
    total = _timed(lambda: fn_steps(n_steps), repeat, clock)
    return n_steps / max(total - setup, 1e-9)


def loops(scn):
    from imftc_bringup.sim import simulate
    return (
        ('plant alone', lambda n: _plant_loop(scn, n)),
        ('lo loop', lambda n: simulate(scn, 'lo', True, sink=None, n_steps=n)),
        ('ekf loop', lambda n: simulate(scn, 'ekf', True, sink=None, n_steps=n)),
    )


def profile(scn, n_steps: int, top: int = 25) -> None:
    import cProfile
    import pstats
    from imftc_bringup.sim import simulate
    pr = cProfile.Profile()
    pr.enable()
    simulate(scn, 'ekf', True, sink=None, n_steps=n_steps)
    pr.disable()
    st = pstats.Stats(pr, stream=sys.stderr)
    st.sort_stats('tottime').print_stats(top)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench_core.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default=None, help='scenario YAML (default: paper.yaml)')
    ap.add_argument('--seconds', type=float, default=2.5, help='simulated time per loop [s]')
    ap.add_argument('--repeat', type=int, default=3, help='best of R runs')
    ap.add_argument('--cpu', action='store_true',
                    help='time with the process CPU time (loaded machine) instead of wall time')
    ap.add_argument('--profile', action='store_true', help='cProfile one EKF loop (stderr)')
    a = ap.parse_args(argv)
    from imftc_bringup.scenario import ScenarioError, load
    path = a.scenario
    if path is None:
        root = os.environ.get('IMFTC_ROOT') or os.path.abspath(
            os.path.join(os.path.dirname(__file__), '..', '..', '..'))
        path = os.path.join(root, DEFAULT_SCENARIO)
    try:
        scn = load(path)
    except ScenarioError as e:
        print(f'bench_core: {e}', file=sys.stderr)
        return 2
    if not (a.seconds > 0 and a.repeat >= 1):
        print('bench_core: --seconds must be > 0 and --repeat >= 1', file=sys.stderr)
        return 2
    n = max(1, int(round(min(a.seconds, scn.run.duration) / scn.run.Ts)))
    clock = time.process_time if a.cpu else time.perf_counter
    for name, fn in loops(scn):
        print(f'{name}: {rate(fn, n, a.repeat, clock):.0f} steps/s', flush=True)
    if a.profile:
        profile(scn, n)
    return 0


if __name__ == '__main__':
    sys.exit(main())
