"""Per-sample computation of the EV node (no ROS): vehicle load torque, EV state, driver reference."""
from __future__ import annotations

from imftc_common import contract as C
from imftc_ev.driver import Driver
from imftc_ev.vehicle import Vehicle

_OMEGA = C.MOTOR_STATE.idx.omega
# Driver.reference() order -> the contract's
_REF = C.REFERENCE.put('omega_ref', 'd_omega_ref', 'dd_omega_ref', 'phi_ref', 'd_phi_ref',
                       'dd_phi_ref')
_EV = C.EV_STATE.put('V_v', 'V_w', 'omega_w', 'slip', 'F_L', 'F_r', 'F_ad', 'F_ro', 'F_pr',
                     'F_sf', 'P_v')


class EVStage:
    """From /motor/state(k): load torque for [t_k, t_k+1], EV state at t_k, reference at t_k."""

    def __init__(self, scn):
        self.Ts = scn.run.Ts
        self.driver = Driver(scn.reference)
        self.vehicle = Vehicle(scn.vehicle) if scn.load.model == 'vehicle' else None
        self.T_const = scn.load.torque

    def step(self, k: int, state):
        ref = _REF(self.driver.reference(k * self.Ts))
        v = self.vehicle
        if v is None:
            return (self.T_const,), (0.0,) * len(C.EV_STATE.fields), ref
        T_L = v.step(state[_OMEGA], self.Ts)
        # every attribute but V_v describes t_k after step(); V_v_k is the speed at t_k
        ev = (v.V_v_k, v.V_w, v.omega_w, v.slip, v.F_L, v.F_r, v.F_ad, v.F_ro, v.F_pr, v.F_sf,
              v.P_v)
        return (T_L,), _EV(ev), ref
