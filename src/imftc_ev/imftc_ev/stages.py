"""Per-sample computation of the EV node (no ROS): vehicle load torque, EV state, driver reference."""
from __future__ import annotations

from imftc_ev.driver import Driver
from imftc_ev.vehicle import Vehicle


class EVStage:
    """From /motor/state(k): load torque for [t_k, t_k+1], EV state at t_k, reference at t_k."""

    def __init__(self, scn):
        self.Ts = scn.run.Ts
        self.driver = Driver(scn.reference)
        self.vehicle = Vehicle(scn.vehicle) if scn.load.model == 'vehicle' else None
        self.T_const = scn.load.torque

    def step(self, k: int, state):
        ref = self.driver.reference(k * self.Ts)
        v = self.vehicle
        if v is None:
            return (self.T_const,), (0.0,) * 11, ref
        T_L = v.step(state[4], self.Ts)
        # every attribute but V_v describes t_k after step(); V_v_k is the speed at t_k
        ev = (v.V_v_k, v.V_w, v.omega_w, v.slip, v.F_L, v.F_r, v.F_ad, v.F_ro, v.F_pr, v.F_sf,
              v.P_v)
        return (T_L,), ev, ref
