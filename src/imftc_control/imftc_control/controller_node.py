"""Controller node: IOLC (eq. 19-30) + FTC (eq. 39-43) on the active observer's estimate."""
from __future__ import annotations

import sys

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import Lockstep
from imftc_common.node_main import param, run
from imftc_control.schema import load_scenario  # noqa: F401  (node_main's loader)
from imftc_control.stages import ControllerStage


def setup(node, scn):
    ctl = ControllerStage(scn, ftc_enabled=param(node, 'ftc', True))

    def compute(k, vals):
        (est, _frame), meas, ref = vals
        volt, ftc = ctl.step(est, meas, ref)
        return ((C.VOLTAGE.name, volt), (C.FTC.name, ftc))

    # the estimate may come from either observer (runtime swap): one per step, any publisher
    return Lockstep(node, scn.run.Ts_ns, scn.run.n_steps, T.CONTROLLER, compute)


def main(argv=None):
    sys.exit(run('controller', sys.modules[__name__], argv))
