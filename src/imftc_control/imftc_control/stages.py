"""Per-sample computation of the controller node (no ROS): FTC + IOLC, or the open-loop source."""
from __future__ import annotations

from imftc_common import contract as C
from imftc_control.controller import make_controller

# contract order -> the positional order DriveController reads (controller.py, iolc.py)
_X_HAT = C.ESTIMATE.take('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega')
_IP_A, _IP_B = C.ESTIMATE.idx.i_pred_alpha, C.ESTIMATE.idx.i_pred_beta
_Y = C.CURRENT_MEASURED.take('i_alpha', 'i_beta', 'i_zero')
_REF = C.REFERENCE.take('omega_ref', 'd_omega_ref', 'dd_omega_ref', 'phi_ref', 'd_phi_ref',
                        'dd_phi_ref')
# DriveController.ftc_values() order -> the contract's
_FTC = C.FTC.put('residual', 'detected', 'f_hat_alpha', 'f_hat_beta', 'f_next_alpha',
                 'f_next_beta', 'd_next_alpha', 'd_next_beta', 'u_ad_alpha', 'u_ad_beta', 'mode',
                 'phase', 'f1_hz', 'f2_hz', 'f3_hz', 'f4_hz')
_VOLT = C.VOLTAGE.put('u_alpha', 'u_beta', 'unused')


class ControllerStage:
    """From estimate(k), measured(k), reference(k): voltage(k) and the FTC record(k)."""

    def __init__(self, scn, ftc_enabled: bool = True):
        self.ctrl = make_controller(scn, scn.run.Ts, ftc_enabled)

    def step(self, est, meas, ref):
        """est, meas, ref: /observer/estimate, /motor/current_measured, /reference values."""
        u_a, u_b = self.ctrl.step(_X_HAT(est), (est[_IP_A], est[_IP_B]), _Y(meas), _REF(ref))
        return _VOLT((u_a, u_b, 0.0)), _FTC(self.ctrl.ftc_values())
