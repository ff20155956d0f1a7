"""Per-sample computations of the plant and of the fault injector (no ROS).

A *stage* is exactly what one node computes for sample k, written once: the node wraps it in
topics, the monolithic simulator calls it in a loop. Same code, same inputs, same order: the
graph and the simulator give bitwise-equal results.
"""
from __future__ import annotations

from imftc_common import contract as C
from imftc_plant.faults import DynamicsFaultSource, SensorFaultInjector
from imftc_plant.motor import InductionMotor

_I_A, _I_B = C.MOTOR_STATE.idx.i_s_alpha, C.MOTOR_STATE.idx.i_s_beta
# what state_values() / InjectorStage.step() build -> the contract's order
_STATE = C.MOTOR_STATE.put('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega',
                           'theta', 'torque_e', 'Rs', 'Rr')
_MEAS = C.CURRENT_MEASURED.put('i_alpha', 'i_beta', 'i_zero')
# SensorFaultInjector.last_error() is (e_alpha, e_beta, e_a, e_b, e_c) (faults.py)
_TRUTH = C.FAULT_TRUTH.put('e_alpha', 'e_beta', 'e_a', 'e_b', 'e_c', 'f_s1', 'f_s2')


class PlantStage:
    """The induction motor (eq. 1-5) with time-varying Rs/Rr and the eq. 1 dynamics fault f_s."""

    def __init__(self, scn):
        self.Ts = scn.run.Ts
        self.change = scn.parameter_change
        self.motor = InductionMotor(scn.drive_model, scn.run.n_sub)
        self.f_s = DynamicsFaultSource(scn.dynamics_faults)
        self._set_factors(0.0)

    def _set_factors(self, t: float) -> None:
        self.motor.set_resistance_factors(*self.change.factors(t))

    def state_values(self):
        """/motor/state values at t_k (contract.MOTOR_STATE.fields order)."""
        x = self.motor.x
        c = self.motor.coeffs
        return _STATE((x[0], x[1], x[2], x[3], x[4], x[5], self.motor.torque_e(), c.Rs, c.Rr))

    def advance(self, k: int, u_a: float, u_b: float, T_L: float) -> None:
        """Integrate from t_k to t_k+1 with voltage(k), load(k), Rs/Rr(t_k) and f_s(t_k) held."""
        f1, f2 = self.f_s(k * self.Ts)
        self.motor.step(u_a, u_b, T_L, self.Ts, f1, f2)
        self._set_factors((k + 1) * self.Ts)


class InjectorStage:
    """Current-sensor faults (eq. 6-7 and per-phase faults) between the plant and the drive."""

    def __init__(self, scn):
        self.Ts = scn.run.Ts
        self.inj = SensorFaultInjector(scn.sensor_faults, seed=scn.run.seed)
        self.f_s = DynamicsFaultSource(scn.dynamics_faults)

    def step(self, k: int, state):
        """From /motor/state(k): (/motor/current_measured values, /fault/truth values)."""
        t = k * self.Ts
        m_a, m_b = self.inj.measure(t, state[_I_A], state[_I_B])
        f1, f2 = self.f_s(t)
        err = self.inj.last_error()
        # zero sequence of the three sensors: the true phase currents of the star-connected
        # machine sum to zero, so (m_a + m_b + m_c)/3 is the mean of the sensor errors
        return _MEAS((m_a, m_b, (err[2] + err[3] + err[4]) / 3.0)), _TRUTH(err + (f1, f2))
