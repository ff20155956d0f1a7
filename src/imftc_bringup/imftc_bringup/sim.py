"""Monolithic reference simulator: every stage of the graph stepped in one loop (the oracle).

It runs the very stage objects the nodes wrap (imftc_*/stages.py) in the lockstep order of the
graph, for k = 0..N:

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


def simulate(scn, observer: str = 'ekf', ftc_enabled: bool = True, sink=None, progress=None,
             n_steps=None, tap=None):
    """Run the closed loop. `sink(k, payloads)` receives the encoded step (None: no encoding);
    `tap(k, values)` the same step unencoded (topic name -> field values, '/clock' excepted).

    Returns the number of steps run (N+1 samples, k = 0..N).
    """
    plant, evs, inj, obs, ctl = build_stages(scn, observer, ftc_enabled)
    N = scn.run.n_steps if n_steps is None else n_steps
    Ts_ns = scn.run.Ts_ns
    enc = Encoders(obs.name) if sink is not None else None
    volt = (0.0, 0.0, 0.0)
    ftc = (0.0,) * len(C.FTC.fields)
    t_wall = time.perf_counter()
    next_report = t_wall + 2.0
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
        if progress is not None and (k & 1023) == 0:
            now = time.perf_counter()
            if now >= next_report:
                next_report = now + 2.0
                progress(k, N, now - t_wall)
    return N + 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='sim.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', required=True, help='scenario YAML (ros_ws/scenarios/...)')
    ap.add_argument('--observer', required=True, help='a registered observer: lo, ekf, mras')
    ap.add_argument('--no-ftc', action='store_true', help='disable fault-tolerant compensation')
    ap.add_argument('--out', required=True, help='output MCAP file')
    ap.add_argument('--quiet', action='store_true')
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
    with BagWriter(a.out, overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)
        n = simulate(scn, a.observer, not a.no_ftc, sink=sw.add_step,
                     progress=None if a.quiet else progress)
    dt = time.perf_counter() - t0
    if not a.quiet:
        print(f'sim: {n} steps in {dt:.1f} s ({n / dt:.0f} steps/s) -> {a.out}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
