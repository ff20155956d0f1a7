"""Throughput of the numerical core: closed-loop steps per second of the monolithic simulator.

Not in the paper (issue 9 item 5: EKF loop >= 100,000 and LO loop >= 150,000 steps/s). Three
loops on the paper scenario, without recording (``sim.run(sink=None)``):

    plant alone: the plant stage (eq. 1-5, RK4) driven by a 311 V / 50 Hz voltage, no load
    lo loop:     the closed loop with the LO, FTC on (plant, EV, injector, LO, IOLC+FTC)
    ekf loop:    the same with the EKF

Each loop runs ``--seconds`` of simulated time (default 2.5 s = 12 500 steps at Ts = 200 us),
best of ``--repeat`` (default 3). Only the loop is timed: the stages are built before the clock
starts (their constant set-up, e.g. the FTC's steady-state Kalman gain, is not a per-step
cost), and one 1-step run before the first timing compiles or loads the kernels and the fused
loop (its time is printed on stderr: "warm-up"). ``--loop stages`` times the Python stage loop
(what the nodes do per message) instead of the compiled loop (fused.py). ``--profile`` adds a
cProfile of one EKF loop (top functions by own time) on stderr. ``--cpu`` times with this
process's CPU time instead of the wall clock: on a machine shared with other jobs the wall
clock measures the scheduler as much as the loop (the loops are single-threaded, so CPU time
is their cost on one core).

    scripts/bench_core.sh [--scenario FILE] [--seconds S] [--repeat R] [--cpu] [--profile]
                          [--loop auto|fused|stages]
"""
from __future__ import annotations

import argparse
import math
import sys
import time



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
        best = min(best, fn(clock))
    return best


def _plant_timed(scn, n_steps: int, clock) -> float:
    t0 = clock()
    _plant_loop(scn, n_steps)
    return clock() - t0


def _loop_timed(scn, observer: str, n_steps: int, clock, loop: str) -> float:
    from imftc_bringup.sim import build_stages, run
    stages = build_stages(scn, observer, True)
    t0 = clock()
    run(scn, stages, n_steps, loop=loop)
    return clock() - t0


def loops(scn, loop: str = 'auto'):
    """(name, timed(n, clock) -> seconds of n steps) per loop."""
    return (
        ('plant alone', lambda n, clock: _plant_timed(scn, n, clock)),
        ('lo loop', lambda n, clock: _loop_timed(scn, 'lo', n, clock, loop)),
        ('ekf loop', lambda n, clock: _loop_timed(scn, 'ekf', n, clock, loop)),
    )


def profile(scn, n_steps: int, top: int = 25, loop: str = 'auto') -> None:
    import cProfile
    import pstats
    from imftc_bringup.sim import simulate
    pr = cProfile.Profile()
    pr.enable()
    simulate(scn, 'ekf', True, sink=None, n_steps=n_steps, loop=loop)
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
    ap.add_argument('--loop', choices=('auto', 'fused', 'stages'), default='auto',
                    help='the compiled loop (fused, auto) or the Python stage loop (stages)')
    a = ap.parse_args(argv)
    from imftc_bringup.scenario import load_for
    scn = load_for('bench_core', a.scenario, 'paper.yaml')
    if scn is None:
        return 2
    if not (a.seconds > 0 and a.repeat >= 1):
        print('bench_core: --seconds must be > 0 and --repeat >= 1', file=sys.stderr)
        return 2
    n = max(1, int(round(min(a.seconds, scn.run.duration) / scn.run.Ts)))
    clock = time.process_time if a.cpu else time.perf_counter
    for name, fn in loops(scn, a.loop):
        warm = fn(1, time.perf_counter)
        print(f'bench_core: {name}: warm-up (compile or cache load) {warm:.2f} s',
              file=sys.stderr, flush=True)
        best = _timed(lambda clock: fn(n, clock), a.repeat, clock)
        print(f'{name}: {n / max(best, 1e-9):.0f} steps/s', flush=True)
    if a.profile:
        profile(scn, n, loop=a.loop)
    return 0


if __name__ == '__main__':
    sys.exit(main())
