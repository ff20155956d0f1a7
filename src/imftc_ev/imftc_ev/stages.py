"""Per-sample computation of the EV node (no ROS): vehicle load torque, EV state, driver reference."""
from __future__ import annotations

import numpy as np

from imftc_common import contract as C
from imftc_ev import ev_kernel as K
from imftc_ev.driver import Driver
from imftc_ev.vehicle import Vehicle


def field_positions() -> np.ndarray:
    """int64[IX_LEN] of ev_kernel.ev_step: the field positions in the contract as it is now
    (an argument, not numba globals: kernels.md)."""
    ix = np.array([C.MOTOR_STATE.idx.omega, C.LOAD_TORQUE.idx.T_L]
                  + [getattr(C.EV_STATE.idx, n) for n in K.EV_FIELDS]
                  + [getattr(C.REFERENCE.idx, n) for n in K.REF_FIELDS], dtype=np.int64)
    assert len(ix) == K.IX_LEN
    return ix


class EVStage:
    """From /motor/state(k): load torque for [t_k, t_k+1], EV state at t_k, reference at t_k.

    The computation is :func:`.ev_kernel.ev_step` (``jit_step``, on ``jit_args``): the
    driver's reference at t_k and, with the vehicle load model, one Vehicle.step; with the
    constant-torque model the load is ``load.torque`` and the EV state is all zero.
    """

    def __init__(self, scn):
        self.Ts = scn.run.Ts
        self.driver = Driver(scn.reference)
        self.vehicle = Vehicle(scn.vehicle) if scn.load.model == 'vehicle' else None
        self.T_const = scn.load.torque
        if self.vehicle is not None:
            vh = self.vehicle.vh
        else:                          # the kernel's constant-torque branch
            vh = np.zeros(K.VH_LEN)
            vh[K.V_T_CONST] = self.T_const
        self.driver.dc[K.D_TS] = self.Ts
        self.jit_step = K.ev_step
        self.jit_args = (field_positions(), self.driver.dc, vh)
        self._state = np.zeros(len(C.MOTOR_STATE.fields))
        self._load = np.zeros(len(C.LOAD_TORQUE.fields))
        self._ev = np.zeros(len(C.EV_STATE.fields))
        self._ref = np.zeros(len(C.REFERENCE.fields))

    def step(self, k: int, state):
        """(load torque, EV state, reference) values of step k (contract orders, tuples)."""
        s = self._state
        s[:] = state
        self.jit_step(k, s, self._load, self._ev, self._ref, *self.jit_args)
        return tuple(self._load.tolist()), tuple(self._ev.tolist()), tuple(self._ref.tolist())
