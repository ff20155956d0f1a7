"""Plant node: the induction motor; publishes /clock and /motor/state, the lockstep's source."""
from __future__ import annotations

import sys
import time

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import Lockstep
from imftc_common.node_main import ConfigError, param, progress_printer, run
from imftc_plant.schema import load_scenario  # noqa: F401  (node_main's loader)
from imftc_plant.stages import PlantStage

_U_A, _U_B, _T_L = C.VOLTAGE.idx.u_alpha, C.VOLTAGE.idx.u_beta, C.LOAD_TORQUE.idx.T_L


def setup(node, scn):
    plant = PlantStage(scn)
    Ts, N = scn.run.Ts, scn.run.n_steps
    realtime = param(node, 'realtime_factor', 0.0)
    if realtime < 0:
        raise ConfigError('parameter realtime_factor: must be >= 0 (0 = as fast as possible)')
    tick = progress_printer(node, Ts, N, param(node, 'progress_period', 2.0))
    pace = {'t0': None, 'misses': 0}

    def compute(k, vals):
        volt, load = vals
        if k > 0:
            plant.advance(k - 1, volt[_U_A], volt[_U_B], load[_T_L])
        if realtime > 0:   # optional real-time mode: step k is due at t0 + k Ts / factor
            now = time.monotonic()
            if pace['t0'] is None:
                pace['t0'] = now
            due = pace['t0'] + k * Ts / realtime
            if now > due + Ts / realtime:
                pace['misses'] += 1
            elif now < due:
                time.sleep(due - now)
            if k == N:
                node.get_logger().info(f"real-time x{realtime:g}: {pace['misses']} deadline "
                                       f'misses in {N + 1} steps')
        tick(k)
        return ((C.CLOCK.name, ()), (C.MOTOR_STATE.name, plant.state_values()))

    return Lockstep(node, scn.run.Ts_ns, N, T.PLANT, compute)


def main(argv=None):
    sys.exit(run('plant', sys.modules[__name__], argv))
