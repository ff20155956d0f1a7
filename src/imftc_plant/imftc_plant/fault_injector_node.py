"""Fault-injector node: true current -> measured current (sensor faults), plus the fault truth."""
from __future__ import annotations

import sys

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import Lockstep
from imftc_common.node_main import run
from imftc_plant.schema import load_scenario  # noqa: F401  (node_main's loader)
from imftc_plant.stages import InjectorStage


def setup(node, scn):
    inj = InjectorStage(scn)

    def compute(k, vals):
        meas, truth = inj.step(k, vals[0])
        return ((C.CURRENT_MEASURED.name, meas), (C.FAULT_TRUTH.name, truth))

    return Lockstep(node, scn.run.Ts_ns, scn.run.n_steps, T.FAULT_INJECTOR, compute)


def main(argv=None):
    sys.exit(run('fault_injector', sys.modules[__name__], argv))
