"""Monolithic reference simulator: every stage of the graph stepped in one loop (the oracle).

It runs the very stage objects the nodes wrap (imftc_*/stages.py) in the lockstep order of the
graph, for k = 0..N (through the stages' kernels in one compiled loop, fused.py, when every stage
has one; else through their Python step()):

    state(k) -> [EV: load(k), ev_state(k), reference(k)]
             -> [injector: measured(k), truth(k)]
             -> [observer: estimate(k) from measured(k), voltage(k-1), ftc(k-1)]
             -> [controller: voltage(k), ftc(k)]
             -> plant advances to state(k+1) with voltage(k), load(k)

and writes the same topics, message types and bytes as the graph's recorder (contract codec,
StepWriter order), so `scripts/report.sh` reads both and the two bags can be compared byte for
byte.
"""
from __future__ import annotations

import argparse
import sys
import time

from imftc_bringup.scenario import ScenarioError, load
from imftc_common import contract as C

_U_A, _U_B, _T_L = C.VOLTAGE.idx.u_alpha, C.VOLTAGE.idx.u_beta, C.LOAD_TORQUE.idx.T_L


def build_stages(scn, observer: str, ftc_enabled: bool):
    """The five stages of a run, constructed exactly as the nodes construct them."""
    from imftc_control.stages import ControllerStage
    from imftc_ev.stages import EVStage
    from imftc_observers.stages import ObserverStage
    from imftc_plant.stages import InjectorStage, PlantStage
    return (PlantStage(scn), EVStage(scn), InjectorStage(scn), ObserverStage(scn, observer),
            ControllerStage(scn, ftc_enabled))


class Encoders:
    """One encoder per topic, in the contract's canonical order (the estimate's encoder carries
    the observer's name as frame_id)."""

    def __init__(self, observer: str):
        self.encs = [(t.name, C.codec(t).encoder(observer) if t is C.ESTIMATE else C.codec(t))
                     for t in C.ALL_TOPICS]

    def encode_step(self, stamp: int, values: dict):
        """Payloads of one step, canonical order; `values` maps topic name -> field values."""
        return tuple(enc.encode(stamp, values[name]) for name, enc in self.encs)


LOOPS = ('auto', 'fused', 'stages')


def simulate(scn, observer: str = 'ekf', ftc_enabled: bool = True, sink=None, progress=None,
             n_steps=None, tap=None, loop: str = 'auto'):
    """Run the closed loop. `sink(k, payloads)` receives the encoded step (None: no encoding);
    `tap(k, values)` the same step unencoded (topic name -> field values).

    loop: 'fused' runs the stages' kernels in one compiled loop (fused.py), 'stages' calls
    each stage's Python step (what a node does per message), 'auto' the fused loop when every
    stage has a kernel. The values are bitwise the same (tests/unit/test_fused.py).
    Returns the number of steps run (N+1 samples, k = 0..N).
    """
    return run(scn, build_stages(scn, observer, ftc_enabled), n_steps, sink, tap, progress,
               loop)


def run(scn, stages, n_steps=None, sink=None, tap=None, progress=None, loop: str = 'auto'):
    """simulate() on stages already built (build_stages): a benchmark times the loop alone."""
    N = scn.run.n_steps if n_steps is None else n_steps
    if use_fused(stages, loop):
        return _run_fused(scn, stages, N, sink, tap, _Progress(progress, N))
    return _run_stages(stages, N, scn.run.Ts_ns, sink, tap, _Progress(progress, N))


def use_fused(stages, loop: str) -> bool:
    """Whether `loop` runs these stages through the fused loop; ValueError naming the problem
    for an unknown loop or for 'fused' with a stage that has no kernel."""
    if loop not in LOOPS:
        raise ValueError(f"loop must be one of {', '.join(LOOPS)}, not {loop!r}")
    from imftc_bringup import fused
    missing = fused.missing(stages)
    if loop == 'fused' and missing:
        raise ValueError(f"loop fused: no kernel for {', '.join(missing)}")
    return loop != 'stages' and not missing


def record(scn, observer: str = 'ekf', ftc_enabled: bool = True, loop: str = 'auto'):
    """The values of a whole run without encoding them (a campaign's run): {topic name:
    (N+1, fields) float64 array in the contract's order} and 't' [s] as a bag's stamps give it
    (k Ts_ns / 1e9), i.e. what report's load_run decodes from the run's bag, bit for bit."""
    import numpy as np
    N = scn.run.n_steps
    out = {t.name: np.empty((N + 1, len(t.fields))) for t in C.ALL_TOPICS if t is not C.CLOCK}

    def rows(k0, arrays):
        for name, a in arrays.items():
            out[name][k0:k0 + len(a)] = a

    def tap(k, values):
        for name, a in out.items():
            a[k] = values[name]
    stages = build_stages(scn, observer, ftc_enabled)
    if use_fused(stages, loop):
        from imftc_bringup import fused
        fused.run(stages, N, scn, rows)
    else:
        _run_stages(stages, N, scn.run.Ts_ns, None, tap, _Progress(None, N))
    out['t'] = np.arange(N + 1, dtype=np.int64) * scn.run.Ts_ns / C.NS_PER_S
    return out


class _Progress:
    """progress(k, N, wall seconds) at most every 2 s (None: never)."""

    def __init__(self, fn, N: int):
        self.fn, self.N = fn, N
        self.t0 = time.perf_counter()
        self.next = self.t0 + 2.0

    def __call__(self, k: int) -> None:
        if self.fn is not None:
            now = time.perf_counter()
            if now >= self.next:
                self.next = now + 2.0
                self.fn(k, self.N, now - self.t0)


def _run_fused(scn, stages, N, sink, tap, progress):
    from imftc_bringup import fused
    Ts_ns = scn.run.Ts_ns
    enc = Encoders(stages[3].name) if sink is not None else None

    def rows(k0, arrays):
        cols = [(name, a.tolist()) for name, a in arrays.items()]
        for j in range(len(cols[0][1])):
            values = {C.CLOCK.name: ()}
            for name, v in cols:
                values[name] = tuple(v[j])
            k = k0 + j
            if enc is not None:
                sink(k, enc.encode_step(k * Ts_ns, values))
            if tap is not None:
                tap(k, values)
    keep = enc is not None or tap is not None
    return fused.run(stages, N, scn, rows if keep else None, progress=progress)


def _run_stages(stages, N, Ts_ns, sink, tap, progress):
    plant, evs, inj, obs, ctl = stages
    enc = Encoders(obs.name) if sink is not None else None
    volt = (0.0, 0.0, 0.0)
    ftc = (0.0,) * len(C.FTC.fields)
    for k in range(N + 1):
        state = plant.state_values()
        load_, ev, ref = evs.step(k, state)
        meas, truth = inj.step(k, state)
        est = obs.step(meas, volt, ftc)
        volt, ftc = ctl.step(est, meas, ref)
        if enc is not None or tap is not None:
            values = {
                C.CLOCK.name: (), C.MOTOR_STATE.name: state, C.CURRENT_MEASURED.name: meas,
                C.FAULT_TRUTH.name: truth, C.ESTIMATE.name: est, C.VOLTAGE.name: volt,
                C.FTC.name: ftc, C.REFERENCE.name: ref, C.LOAD_TORQUE.name: load_,
                C.EV_STATE.name: ev}
            if enc is not None:
                sink(k, enc.encode_step(k * Ts_ns, values))
            if tap is not None:
                tap(k, values)
        if k < N:
            plant.advance(k, volt[_U_A], volt[_U_B], load_[_T_L])
        if (k & 1023) == 0:
            progress(k)
    return N + 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='sim.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', required=True, help='scenario YAML (ros_ws/scenarios/...)')
    ap.add_argument('--observer', required=True, help='a registered observer: lo, ekf, mras')
    ap.add_argument('--no-ftc', action='store_true', help='disable fault-tolerant compensation')
    ap.add_argument('--out', required=True, help='output MCAP file')
    ap.add_argument('--quiet', action='store_true')
    ap.add_argument('--loop', choices=LOOPS, default='auto',
                    help='fused (compiled loop), stages (Python stage loop), auto (default)')
    a = ap.parse_args(argv)
    from imftc_observers.registry import name_error
    err = name_error(a.observer)
    if err:
        print(f'sim: {err}', file=sys.stderr)
        return 2
    try:
        scn = load(a.scenario)
    except ScenarioError as e:
        print(f'sim: {e}', file=sys.stderr)
        return 2
    from imftc_common.bag import BagWriter
    Ts = scn.run.Ts

    def progress(k, N, dt):
        print(f'sim: t = {k * Ts:7.3f} s / {N * Ts:.3f} s   {k / dt:8.0f} steps/s', flush=True)

    t0 = time.perf_counter()
    from imftc_common.steps import StepWriter
    stages = build_stages(scn, a.observer, not a.no_ftc)
    try:
        use_fused(stages, a.loop)       # a refused --loop, before the bag is created
    except ValueError as e:
        print(f'sim: {e}', file=sys.stderr)
        return 2
    with BagWriter(a.out, overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)
        n = run(scn, stages, sink=sw.add_step, progress=None if a.quiet else progress,
                loop=a.loop)
    dt = time.perf_counter() - t0
    if not a.quiet:
        print(f'sim: {n} steps in {dt:.1f} s ({n / dt:.0f} steps/s) -> {a.out}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
