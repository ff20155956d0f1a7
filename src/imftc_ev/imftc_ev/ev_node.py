"""EV node: vehicle longitudinal dynamics (load torque at the shaft) and the driver's reference."""
from __future__ import annotations

import sys

from imftc_common import contract as C
from imftc_common.lockstep import Input, Lockstep
from imftc_common.node_main import run
from imftc_ev.stages import EVStage


def setup(node, scn):
    ev = EVStage(scn)

    def compute(k, vals):
        load, state, ref = ev.step(k, vals[0])
        return ((C.LOAD_TORQUE.name, load), (C.EV_STATE.name, state), (C.REFERENCE.name, ref))

    ls = Lockstep(node, scn.run.Ts_ns, scn.run.n_steps, [Input(C.MOTOR_STATE)],
                  [C.LOAD_TORQUE, C.EV_STATE, C.REFERENCE], compute)
    return ls, False, None


def main(argv=None):
    sys.exit(run('ev', setup, argv))
