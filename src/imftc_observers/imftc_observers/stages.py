"""Per-sample computation of an observer node (no ROS): FTC-corrected measurement -> estimate."""
from __future__ import annotations

import numpy as np

from imftc_common import contract as C
from imftc_observers import stage_kernel as SK
from imftc_observers.base import make_observer
from imftc_observers.stage_kernel import two_sensor_current  # noqa: F401  (the stage's API)

# field positions, from the contract's names (module constants: the MRAS's Python step)
_M, _V, _F = C.CURRENT_MEASURED.idx, C.VOLTAGE.idx, C.FTC.idx
_M_A, _M_B, _M_Z = _M.i_alpha, _M.i_beta, _M.i_zero
_U_A, _U_B = _V.u_alpha, _V.u_beta
_DET, _PHASE = _F.detected, _F.phase
_FN_A, _FN_B, _DN_A, _DN_B = _F.f_next_alpha, _F.f_next_beta, _F.d_next_alpha, _F.d_next_beta
# the estimate as step() builds it -> the contract's order
_EST = C.ESTIMATE.put('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega',
                      'i_pred_alpha', 'i_pred_beta')
# an estimate (contract order) -> the observer's state vector order (reset)
_X_OF_EST = C.ESTIMATE.take('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega')
# the fields the stage kernel reads and writes, in stage_kernel's X_* order
_IX_FIELDS = (('CURRENT_MEASURED', ('i_alpha', 'i_beta', 'i_zero')),
              ('VOLTAGE', ('u_alpha', 'u_beta')),
              ('FTC', ('detected', 'phase', 'f_next_alpha', 'f_next_beta', 'd_next_alpha',
                       'd_next_beta')),
              ('ESTIMATE', ('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega',
                            'i_pred_alpha', 'i_pred_beta')))


def field_positions() -> np.ndarray:
    """int64[IX_LEN] of the stage kernel: the field positions in the contract as it is now
    (an argument, not numba globals: kernels.md)."""
    ix = np.array([getattr(getattr(C, topic).idx, n) for topic, names in _IX_FIELDS
                   for n in names], dtype=np.int64)
    assert len(ix) == SK.IX_LEN
    return ix


_KERNELS = {'lo': SK.lo_stage_step, 'ekf': SK.ekf_stage_step}


class ObserverStage:
    """From measured(k), voltage(k-1), ftc(k-1): the /observer/estimate values of step k.

    With a phase sensor isolated (FTC record 'phase' != 0) the measurement is rebuilt from the
    two healthy sensors of THIS sample (two_sensor_current). Otherwise the FTC record of step
    k-1 carries the predicted sensor fault for step k (measurement
    correction) and the dynamics-fault estimate used over [t_k-1, t_k] (so the observer's model
    matches the eq. 43-compensated plant); both are zero until the FTC has detected a fault.
    """

    def __init__(self, scn, name: str):
        self.obs = make_observer(name, scn.drive_model, scn.run.Ts, scn.observers[name])
        self.name = self.obs.name
        # the kernel runs on the observer's own arrays: reset() (swap, fail-over) and every
        # attribute of the observer (x_hat, r_factor, ...) see the kernel's state
        kernel = _KERNELS.get(self.name)
        if kernel is None:       # no kernel (the MRAS): the Python step below
            self.jit_step = None
            self.jit_args = ()
        else:
            self.jit_step = kernel
            self.jit_args = (field_positions(),) + self.obs.jit_arrays
        self._meas = np.zeros(len(C.CURRENT_MEASURED.fields))
        self._volt = np.zeros(len(C.VOLTAGE.fields))
        self._ftc = np.zeros(len(C.FTC.fields))
        self._est = np.zeros(len(C.ESTIMATE.fields))

    def step(self, meas, volt_prev, ftc_prev):
        """The estimate values of step k (contract order, a tuple of floats): the compiled
        stage (stage_kernel.lo_stage_step / ekf_stage_step), or the MRAS's Python step."""
        if self.jit_step is None:
            return self._py_step(meas, volt_prev, ftc_prev)
        m, v, f, e = self._meas, self._volt, self._ftc, self._est
        m[:] = meas
        v[:] = volt_prev
        f[:] = ftc_prev
        self.jit_step(m, v, f, e, *self.jit_args)
        return tuple(e.tolist())

    def _py_step(self, meas, volt_prev, ftc_prev):
        """The step of an observer without a kernel (jit_step None: the MRAS)."""
        o = self.obs
        o.hold_resistance = ftc_prev[_DET] > 0.5          # FTC 'detected' (Observer docstring)
        phase = int(ftc_prev[_PHASE])
        if phase:
            y_a, y_b = two_sensor_current(meas[_M_A], meas[_M_B], meas[_M_Z], phase)
        else:
            y_a, y_b = meas[_M_A] - ftc_prev[_FN_A], meas[_M_B] - ftc_prev[_FN_B]
        o.step(y_a, y_b, volt_prev[_U_A], volt_prev[_U_B], ftc_prev[_DN_A], ftc_prev[_DN_B])
        x = o.x_hat
        return _EST((x[0], x[1], x[2], x[3], x[4], o.i_pred[0], o.i_pred[1]))

    def reset(self, est) -> None:
        """Bumpless take-over: continue from another observer's last published estimate
        (contract order)."""
        self.obs.reset(_X_OF_EST(est)[:5])
