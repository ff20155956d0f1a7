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
identification) returns a non-zero event code before it changes its state; the loop then
returns to Python, which calls ``stage.event(code)`` and re-enters the loop at the same step and
stage. A configuration with a stage that has no kernel (the MRAS observer, the open-loop
controller) runs the Python stage loop instead (``available``).

The loop runs in chunks of ``CHUNK`` steps; with recording, the values of a chunk are rows of
one array per topic (memory bounded by the chunk, not by the run), handed to the caller as rows
of Python floats, which the contract's codec packs into the same bytes as the stage loop's.

The loop is compiled per combination of kernels (they are arguments), when first called in a
process: functions passed as arguments are not cacheable by numba, and a cached caller would
not notice a change of a kernel in another file. The kernels themselves come from the cache.
"""
from __future__ import annotations

import numpy as np

from imftc_common import contract as C
from imftc_common.jit import njit

CHUNK = 4096

# where a step resumes after an event: the injector or the controller (earlier stages are done)
FROM_START, FROM_INJECTOR, FROM_CONTROLLER = 0, 2, 4

# row arrays, one per topic of the closed loop (the clock has no values)
_ROWS = (C.MOTOR_STATE, C.LOAD_TORQUE, C.EV_STATE, C.REFERENCE, C.CURRENT_MEASURED,
         C.FAULT_TRUTH, C.ESTIMATE, C.VOLTAGE, C.FTC)


@njit
def _loop(k0, k_end, N, resume, base, stride,
          plant_state, plant_advance, pargs, ev_step, eargs, inj_step, iargs,
          obs_step, oargs, ctl_step, cargs,
          state, load, ev, ref, meas, truth, est, volt, ftc, volt_prev, ftc_prev):
    """Steps k0..k_end-1 (sim.simulate's order); values of step k in row (k - base) * stride.

    Returns (next k, resume stage, event code): code 0 when k_end was reached."""
    for k in range(k0, k_end):
        r = (k - base) * stride
        if resume == FROM_START:
            plant_state(state[r], *pargs)
            ev_step(k, state[r], load[r], ev[r], ref[r], *eargs)
        if resume <= FROM_INJECTOR:
            code = inj_step(k, state[r], meas[r], truth[r], *iargs)
            if code != 0:
                return k, FROM_INJECTOR, code
            obs_step(meas[r], volt_prev, ftc_prev, est[r], *oargs)
        code = ctl_step(est[r], meas[r], ref[r], volt[r], ftc[r], *cargs)
        if code != 0:
            return k, FROM_CONTROLLER, code
        resume = FROM_START
        volt_prev[:] = volt[r]
        ftc_prev[:] = ftc[r]
        if k < N:
            plant_advance(k, volt[r], load[r], *pargs)
    return k_end, FROM_START, 0


def available(stages) -> bool:
    """True when every stage of the run has a kernel (else sim.py runs the Python stage loop)."""
    plant, evs, inj, obs, ctl = stages
    return all(getattr(s, a, None) is not None for s, a in (
        (plant, 'jit_state'), (plant, 'jit_advance'), (evs, 'jit_step'), (inj, 'jit_step'),
        (obs, 'jit_step'), (ctl, 'jit_step')))


def run(stages, N: int, rows=None, chunk: int = None, progress=None):
    """Run steps 0..N of the closed loop through the stages' kernels.

    rows(k0, arrays): called after each chunk with k0 and the chunk's value arrays (topic ->
    (n, fields) float64, contract order; the same objects are reused for the next chunk); None:
    nothing is kept (one row per topic, overwritten every step). progress(k): after each chunk.
    """
    plant, evs, inj, obs, ctl = stages
    chunk = CHUNK if chunk is None else chunk
    handlers = {FROM_INJECTOR: inj.event, FROM_CONTROLLER: ctl.event}
    n_rows = chunk if rows is not None else 1
    stride = 1 if rows is not None else 0
    arr = {t.name: np.zeros((n_rows, len(t.fields))) for t in _ROWS}
    volt_prev = np.zeros(len(C.VOLTAGE.fields))
    ftc_prev = np.zeros(len(C.FTC.fields))
    a = [arr[t.name] for t in _ROWS]
    k = 0
    while k <= N:
        base = k
        k_end = min(N + 1, k + chunk)
        resume = FROM_START
        while True:
            k, resume, code = _loop(k, k_end, N, resume, base, stride,
                                    plant.jit_state, plant.jit_advance, plant.jit_args,
                                    evs.jit_step, evs.jit_args, inj.jit_step, inj.jit_args,
                                    obs.jit_step, obs.jit_args, ctl.jit_step, ctl.jit_args,
                                    *a, volt_prev, ftc_prev)
            if code == 0:
                break
            handlers[resume](code)
        if rows is not None:
            rows(base, {name: v[:k_end - base] for name, v in arr.items()})
        if progress is not None:
            progress(k_end - 1)
    return N + 1
