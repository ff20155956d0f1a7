"""The closed loop of sim.py compiled into one loop over the stages' kernels (issue 9, item 5).

Not in the paper (implementation). Every stage (imftc_*/stages.py) computes its sample k in a
numba kernel that its Python ``step()`` calls, so the graph's nodes run those kernels one
message at a time. This module calls the SAME kernels, in the lockstep order of sim.py, from one
compiled loop: no Python between the stages, so a step costs what its arithmetic costs. Same
kernels, same inputs, same order: the values are bitwise those of the stage loop and of the
graph (tests/unit/test_fused.py; the bags are ``cmp``-equal).

A stage publishes its kernel and the arrays it works on (``jit_step`` / ``jit_args``, for the
plant ``jit_state`` / ``jit_advance``; calling convention in docs/performance.md). A kernel that
needs Python for a rare piece of work (a block of pre-drawn noise, the FFT of the FTC's tone
identification) returns a non-zero event code; the loop then returns to Python, which calls
``stage.event(code)`` and re-enters the loop at the same step and stage. The kernel is
resumable, not side-effect free: what it did before the event is either idempotent (the
injector's plan selection) or recorded in its state so that the second call skips it (the FTC's
resume flag SI_RESUME). A configuration with a stage that has no kernel (the MRAS observer, the open-loop
controller) runs the Python stage loop instead (``available``).

The loop runs in chunks of ``CHUNK`` steps; with recording, the values of a chunk are rows of
one array per topic (memory bounded by the chunk, not by the run), handed to the caller as rows
of Python floats, which the contract's codec packs into the same bytes as the stage loop's.

The loop calls the kernels as module globals, so it is compiled once (on first use, for the
one type signature of its arguments) and cached on disk like the kernels. numba does not notice
that a callee in another file changed; scripts/setup.sh empties the cache when any kernel
source (this file included) changes. The observer is the one stage with several kernels: the
loop branches on which one runs, and the other branch gets placeholder arrays of the right
types, never read (``_placeholder_args``). A further observer needs its branch here; until then
it runs the Python stage loop.
"""
from __future__ import annotations

import numpy as np

from imftc_common import contract as C
from imftc_common.jit import njit
from imftc_control.controller_kernel import controller_step
from imftc_ev.ev_kernel import ev_step
from imftc_observers.stage_kernel import ekf_stage_step, lo_stage_step
from imftc_plant.motor_kernel import inject_step, plant_advance, plant_state

CHUNK = 4096

# where a step resumes after an event: the injector or the controller (earlier stages are done)
FROM_START, FROM_INJECTOR, FROM_CONTROLLER = 0, 2, 4

# row arrays, one per topic of the closed loop (the clock has no values)
_ROWS = (C.MOTOR_STATE, C.LOAD_TORQUE, C.EV_STATE, C.REFERENCE, C.CURRENT_MEASURED,
         C.FAULT_TRUTH, C.ESTIMATE, C.VOLTAGE, C.FTC)


# the observer kernels the loop has a branch for, by the branch's number
OBSERVER_KERNELS = (lo_stage_step, ekf_stage_step)
_OBSERVER_NAMES = ('lo', 'ekf')


@njit(cache=True)
def _loop(k0, k_end, N, resume, base, stride, pargs, eargs, iargs, obs, lo_args, ekf_args,
          cargs, state, load, ev, ref, meas, truth, est, volt, ftc, volt_prev, ftc_prev, done):
    """Steps k0..k_end-1 (sim.simulate's order); values of step k in row (k - base) * stride.
    obs: the observer's branch (OBSERVER_KERNELS index); done[0]: the steps completed so far
    (what a failed run still hands on).

    Returns (next k, resume stage, event code): code 0 when k_end was reached."""
    for k in range(k0, k_end):
        r = (k - base) * stride
        if resume == FROM_START:
            plant_state(state[r], *pargs)
            ev_step(k, state[r], load[r], ev[r], ref[r], *eargs)
        if resume <= FROM_INJECTOR:
            code = inject_step(k, state[r], meas[r], truth[r], *iargs)
            if code != 0:
                return k, FROM_INJECTOR, code
            if obs == 0:
                lo_stage_step(meas[r], volt_prev, ftc_prev, est[r], *lo_args)
            else:
                ekf_stage_step(meas[r], volt_prev, ftc_prev, est[r], *ekf_args)
        code = controller_step(est[r], meas[r], ref[r], volt[r], ftc[r], *cargs)
        if code != 0:
            return k, FROM_CONTROLLER, code
        resume = FROM_START
        volt_prev[:] = volt[r]
        ftc_prev[:] = ftc[r]
        if k < N:
            plant_advance(k, volt[r], load[r], *pargs)
        done[0] = k + 1
    return k_end, FROM_START, 0


_PLACEHOLDERS = {}


def _placeholder_args(scn, name: str):
    """jit_args of an observer stage the run does not use: the loop's other branch needs
    arrays of the right types (never read). Built once per process from the run's scenario."""
    if name not in _PLACEHOLDERS:
        from imftc_observers.stages import ObserverStage
        _PLACEHOLDERS[name] = ObserverStage(scn, name).jit_args
    return _PLACEHOLDERS[name]


def missing(stages) -> list:
    """The stages of the run whose step is not a kernel this loop calls (empty: the fused loop
    can run it; else sim.py runs the Python stage loop)."""
    plant, evs, inj, obs, ctl = stages
    out = []
    if (getattr(plant, 'jit_state', None) is not plant_state
            or getattr(plant, 'jit_advance', None) is not plant_advance):
        out.append('plant')
    if getattr(evs, 'jit_step', None) is not ev_step:
        out.append('ev')
    if getattr(inj, 'jit_step', None) is not inject_step:
        out.append('fault_injector')
    if getattr(obs, 'jit_step', None) not in OBSERVER_KERNELS:
        out.append(f'observer {obs.name}')
    if getattr(ctl, 'jit_step', None) is not controller_step:
        out.append(f"controller ({type(getattr(ctl, 'ctrl', ctl)).__name__})")
    return out


def available(stages) -> bool:
    """True when every stage of the run computes its step with the kernel this loop calls."""
    return not missing(stages)


def run(stages, N: int, scn, rows=None, chunk: int = None, progress=None):
    """Run steps 0..N of the closed loop through the stages' kernels (``available`` must hold).

    scn: the run's scenario (the placeholder arrays of the observer branch not taken).
    rows(k0, arrays): called after each chunk with k0 and the chunk's value arrays (topic ->
    (n, fields) float64, contract order; the same objects are reused for the next chunk); None:
    nothing is kept (one row per topic, overwritten every step). If a kernel or an event
    raises, the chunk's completed steps are handed to rows first (as the stage loop has
    handed on every step before the failure). progress(k): after each chunk.
    """
    plant, evs, inj, obs, ctl = stages
    chunk = CHUNK if chunk is None else chunk
    handlers = {FROM_INJECTOR: inj.event, FROM_CONTROLLER: ctl.event}
    n_rows = chunk if rows is not None else 1
    stride = 1 if rows is not None else 0
    arr = {t.name: np.zeros((n_rows, len(t.fields))) for t in _ROWS}
    volt_prev = np.zeros(len(C.VOLTAGE.fields))
    ftc_prev = np.zeros(len(C.FTC.fields))
    done = np.zeros(1, np.int64)
    a = [arr[t.name] for t in _ROWS]
    branch = OBSERVER_KERNELS.index(obs.jit_step)
    o_args = [obs.jit_args if b == branch else _placeholder_args(scn, name)
              for b, name in enumerate(_OBSERVER_NAMES)]
    k = 0
    while k <= N:
        base = k
        done[0] = k
        k_end = min(N + 1, k + chunk)
        resume = FROM_START
        try:
            while True:
                k, resume, code = _loop(k, k_end, N, resume, base, stride, plant.jit_args,
                                        evs.jit_args, inj.jit_args, branch, *o_args,
                                        ctl.jit_args, *a, volt_prev, ftc_prev, done)
                if code == 0:
                    break
                handlers[resume](code)
        except BaseException:
            if rows is not None and done[0] > base:
                rows(base, {name: v[:done[0] - base] for name, v in arr.items()})
            raise
        if rows is not None:
            rows(base, {name: v[:k_end - base] for name, v in arr.items()})
        if progress is not None:
            progress(k_end - 1)
    return N + 1


def main() -> int:
    """Compile, or load from the cache, every stage kernel (at the imports above) and this loop
    (one step of smoke.yaml): ``python -m imftc_bringup.fused``. scripts/env.sh runs it once per
    kernel change, so that no node and no run of the checkout compiles."""
    import os
    from imftc_bringup.scenario import load
    from imftc_bringup.sim import build_stages
    root = os.environ.get('IMFTC_ROOT') or os.path.abspath(
        os.path.join(os.path.dirname(__file__), '..', '..', '..'))
    scn = load(os.path.join(root, 'ros_ws', 'scenarios', 'smoke.yaml'))
    run(build_stages(scn, _OBSERVER_NAMES[0], True), 1, scn)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
