"""Per-sample computations of the plant and of the fault injector (no ROS).

A *stage* is exactly what one node computes for sample k, written once: the node wraps it in
topics, the monolithic simulator calls it in a loop. Same code, same inputs, same order: the
graph and the simulator give bitwise-equal results.

Both stages run compiled kernels (motor_kernel.py) on arrays created here once
(``jit_args``); the fused closed loop calls the same kernels through ``jit_state`` /
``jit_advance`` (plant) and ``jit_step`` / ``event`` (injector) on topic value arrays in the
contract's field order (docs/performance.md).
"""
from __future__ import annotations

import numpy as np

from imftc_common import contract as C
from imftc_plant import motor_kernel as MK
from imftc_plant.faults import DynamicsFaultSource, SensorFaultInjector
from imftc_plant.motor import N_STATE, check_model

_I_A, _I_B = C.MOTOR_STATE.idx.i_s_alpha, C.MOTOR_STATE.idx.i_s_beta


class PlantStage:
    """The induction motor (eq. 1-5) with time-varying Rs/Rr and the eq. 1 dynamics fault f_s.

    Rs, Rr take two values over a run (scenario ``parameter_change``: nominal, or scaled by
    the factors for start <= t < end), so both coefficient rows are computed here, by
    ``MotorParams.coefficients`` as before, and the kernel selects one per sample.
    """

    def __init__(self, scn):
        self.Ts = scn.run.Ts
        self.change = ch = scn.parameter_change
        params, n_sub = scn.drive_model, scn.run.n_sub
        check_model(params, n_sub)
        rows = (params.coefficients(), params.coefficients(ch.Rs_factor, ch.Rr_factor))
        pc = np.zeros(MK.PC_LEN)
        pc[MK.PC_TS], pc[MK.PC_H] = self.Ts, self.Ts / n_sub
        pc[MK.PC_START], pc[MK.PC_END] = ch.start, ch.end
        pc[MK.PC_RS:MK.PC_RS + 2] = rows[0].Rs, rows[1].Rs
        pc[MK.PC_RR:MK.PC_RR + 2] = rows[0].Rr, rows[1].Rr
        pix = np.zeros(MK.PI_LEN, dtype=np.int64)
        pix[MK.PI_NSUB] = n_sub
        pix[MK.PI_U_A:] = MK.plant_positions(C)
        cv = np.array([MK.coeff_vector(c) for c in rows])
        self.x = np.zeros(N_STATE)            # the state vector of motor.py (STATE_NAMES)
        self.f_s = DynamicsFaultSource(scn.dynamics_faults)
        self.jit_args = (self.x, pc, pix, cv, np.empty(MK.SCRATCH_LEN), *self.f_s.jit_args)
        self.jit_state = MK.plant_state
        self.jit_advance = MK.plant_advance
        self._out = np.zeros(len(C.MOTOR_STATE.fields))
        self._state_args = self.jit_args[:4]      # what motor_state reads: x, pc, pix, cv
        self._set_factors(0.0)

    def _set_factors(self, t: float) -> None:
        MK.select_resistances(t, self.jit_args[1], self.jit_args[2])

    def state_values(self):
        """/motor/state values at t_k (contract.MOTOR_STATE.fields order)."""
        MK.motor_state(self._out, *self._state_args)
        return tuple(self._out.tolist())

    def advance(self, k: int, u_a: float, u_b: float, T_L: float) -> None:
        """Integrate from t_k to t_k+1 with voltage(k), load(k), Rs/Rr(t_k) and f_s(t_k) held."""
        MK.plant_step(k, u_a, u_b, T_L, *self.jit_args)


class InjectorStage:
    """Current-sensor faults (eq. 6-7 and per-phase faults) between the plant and the drive."""

    def __init__(self, scn):
        self.Ts = scn.run.Ts
        self.inj = SensorFaultInjector(scn.sensor_faults, seed=scn.run.seed)
        self.f_s = DynamicsFaultSource(scn.dynamics_faults)
        self.jit_args = (*self.inj.jit_args, *self.f_s.jit_args, MK.injector_positions(C),
                         np.array([self.Ts]))
        self.jit_step = MK.inject_step
        self._meas = np.zeros(len(C.CURRENT_MEASURED.fields))
        self._truth = np.zeros(len(C.FAULT_TRUTH.fields))

    def event(self, code: int) -> None:
        """A kernel event of sample k (motor_kernel.EV_*: a noise refill, a NaN time)."""
        self.inj.event(code)

    def step(self, k: int, state):
        """From /motor/state(k): (/motor/current_measured values, /fault/truth values)."""
        meas, truth, a = self._meas, self._truth, self.jit_args
        i_a, i_b = state[_I_A], state[_I_B]
        code = MK.inject(k, i_a, i_b, meas, truth, *a)
        while code:
            self.event(code)
            code = MK.inject(k, i_a, i_b, meas, truth, *a)
        return tuple(meas.tolist()), tuple(truth.tolist())
