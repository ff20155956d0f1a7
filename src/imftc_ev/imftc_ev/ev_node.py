"""EV node: vehicle longitudinal dynamics (load torque at the shaft) and the driver's reference."""
from __future__ import annotations

import sys

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import Lockstep
from imftc_common.node_main import run
from imftc_ev.schema import load_scenario  # noqa: F401  (node_main's loader)
from imftc_ev.stages import EVStage


def setup(node, scn):
    ev = EVStage(scn)

    def compute(k, vals):
        load, state, ref = ev.step(k, vals[0])
        return ((C.LOAD_TORQUE.name, load), (C.EV_STATE.name, state), (C.REFERENCE.name, ref))

    return Lockstep(node, scn.run.Ts_ns, scn.run.n_steps, T.EV, compute)


def main(argv=None):
    sys.exit(run('ev', sys.modules[__name__], argv))
