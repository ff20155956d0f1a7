"""Per-sample computation of the controller node (no ROS): FTC + IOLC, or the open-loop source."""
from __future__ import annotations

import numpy as np

from imftc_common import contract as C
from imftc_control import controller_kernel as K
from imftc_control.controller import make_controller, run_step

# open-loop source (not compiled): contract order -> the positional order it reads
_X_HAT = C.ESTIMATE.take('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega')
_IP_A, _IP_B = C.ESTIMATE.idx.i_pred_alpha, C.ESTIMATE.idx.i_pred_beta
_Y = C.CURRENT_MEASURED.take('i_alpha', 'i_beta', 'i_zero')
_REF = C.REFERENCE.take('omega_ref', 'd_omega_ref', 'dd_omega_ref', 'phi_ref', 'd_phi_ref',
                        'dd_phi_ref')
# DriveController.ftc_values() order -> the contract's
_FTC_ORDER = ('residual', 'detected', 'f_hat_alpha', 'f_hat_beta', 'f_next_alpha',
              'f_next_beta', 'd_next_alpha', 'd_next_beta', 'u_ad_alpha', 'u_ad_beta', 'mode',
              'phase', 'f1_hz', 'f2_hz', 'f3_hz', 'f4_hz')
_FTC = C.FTC.put(*_FTC_ORDER)
_VOLT_ORDER = ('u_alpha', 'u_beta', 'unused')
_VOLT = C.VOLTAGE.put(*_VOLT_ORDER)


def _positions():
    """controller_kernel's ix: where each field it reads/writes sits in the contract's order
    (built at stage construction: tests/unit/test_named_fields.py reorders the contract)."""
    ix = np.zeros(K.IX_LEN, np.int64)
    for base, topic, names in (
            (K.IX_EST, C.ESTIMATE, ('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta',
                                    'omega')),
            (K.IX_MEAS, C.CURRENT_MEASURED, ('i_alpha', 'i_beta', 'i_zero')),
            (K.IX_REF, C.REFERENCE, ('omega_ref', 'd_omega_ref', 'dd_omega_ref', 'phi_ref',
                                     'd_phi_ref', 'dd_phi_ref')),
            (K.IX_VOLT, C.VOLTAGE, _VOLT_ORDER), (K.IX_FTC, C.FTC, _FTC_ORDER)):
        for j, name in enumerate(names):
            ix[base + j] = getattr(topic.idx, name)
    return ix


class ControllerStage:
    """From estimate(k), measured(k), reference(k): voltage(k) and the FTC record(k).

    IOLC mode: ``jit_step(est, meas, ref, volt_out, ftc_out, *jit_args) -> int64`` is
    controller_kernel.controller_step (non-zero: an event code, run ``event(code)`` and call
    again with the same inputs); step() does exactly that. Open loop: ``jit_step = None``.
    """

    def __init__(self, scn, ftc_enabled: bool = True):
        self.ctrl = make_controller(scn, scn.run.Ts, ftc_enabled)
        core = getattr(self.ctrl, 'core_args', None)
        if core is None:
            self.jit_step = None
            self.jit_args = ()
            return
        self.jit_step = K.controller_step
        self.jit_args = (_positions(), *core)
        self._io = tuple(np.zeros(len(t.fields)) for t in (C.ESTIMATE, C.CURRENT_MEASURED,
                                                             C.REFERENCE, C.VOLTAGE, C.FTC))

    def event(self, code: int) -> None:
        """The rare Python work jit_step asked for (the FTC's tone identification)."""
        self.ctrl.event(code)

    def step(self, est, meas, ref):
        """est, meas, ref: /observer/estimate, /motor/current_measured, /reference values."""
        if self.jit_step is None:
            u_a, u_b = self.ctrl.step(_X_HAT(est), (est[_IP_A], est[_IP_B]), _Y(meas),
                                      _REF(ref))
            return _VOLT((u_a, u_b, 0.0)), _FTC(self.ctrl.ftc_values())
        v, f = run_step(self._io, est, meas, ref, self.jit_args, self.event)
        return tuple(v.tolist()), tuple(f.tolist())
