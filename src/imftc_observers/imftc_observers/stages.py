"""Per-sample computation of an observer node (no ROS): FTC-corrected measurement -> estimate."""
from __future__ import annotations

from imftc_common import contract as C
from imftc_observers.base import make_observer

_S3 = 3.0 ** 0.5
# field positions, from the contract's names (module constants: free on the hot path)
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


def two_sensor_current(i_alpha: float, i_beta: float, i_zero: float, phase: int):
    """(i_alpha, i_beta) from the two healthy phase sensors when sensor `phase` (1-3 = a-c)
    is isolated (not in the paper; issue 8). The sensor readings are m_x = inverse Clarke
    (i_alpha, i_beta) + i_zero; the star connection gives the third current as minus the sum
    of the two others."""
    m_a = i_alpha + i_zero
    m_b = -0.5 * i_alpha + 0.5 * _S3 * i_beta + i_zero
    m_c = -0.5 * i_alpha - 0.5 * _S3 * i_beta + i_zero
    if phase == 1:
        m_a = -(m_b + m_c)
    elif phase == 2:
        m_b = -(m_a + m_c)
    else:
        m_c = -(m_a + m_b)
    return m_a, (m_b - m_c) / _S3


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

    def step(self, meas, volt_prev, ftc_prev):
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
