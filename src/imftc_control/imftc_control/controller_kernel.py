"""Compiled control period of the drive controller: FTC (eq. 39-43) + IOLC (eq. 19-30).

Not in the paper (implementation, issue 9 item 5). :func:`controller_step` is
``ControllerStage.jit_step`` (calling convention: docs/architecture.md, the fused loop): from
the observer's estimate, the measured current and the reference of sample k it writes the
voltage and the /control/ftc record of sample k. ``DriveController.step`` calls the same
function (with its own positions), so the node, the simulator and the fused loop run one code
path. Expressions and order are those of DriveController.step before it (bags unchanged).

Topic field positions come in ``ix`` (built by the caller from the contract), never as
globals. An event code returned by the FTC (ftc_kernel.EV_IDENTIFY) is returned before the
estimator, the IOLC or the outputs are touched, with the FTC's progress saved: the caller
runs ``event(code)`` and calls again with the same inputs, which resumes the step.
"""
from __future__ import annotations

from imftc_common.jit import njit
from imftc_control import ftc_kernel as F
from imftc_control.iolc_kernel import iolc_step, limit_voltage

# ix: positions of the fields read and written (in est, meas, ref, volt_out, ftc_out)
IX_EST = 0        # 5: i_s_alpha, i_s_beta, phi_r_alpha, phi_r_beta, omega
IX_MEAS = 5       # 3: i_alpha, i_beta, i_zero
IX_REF = 8        # 6: omega_ref, d_omega_ref, dd_omega_ref, phi_ref, d_phi_ref, dd_phi_ref
IX_VOLT = 14      # 3: u_alpha, u_beta, unused
IX_FTC = 17       # 16: DriveController.ftc_values order (ftc_kernel.ftc_values)
IX_LEN = 33
CC_U_MAX, CC_LEN = 0, 1                   # cc: float constants
CI_ARM_STEPS, CI_SETTLED, CI_LEN = 0, 1, 2    # ci: arm delay (steps), settled counter

_A = 'f8[::1]'
_M = 'f8[:, ::1]'


@njit(f'i8({_A}, {_A}, {_A}, {_A}, {_A}, i8[::1], {_A}, i8[::1], {_A}, {_A}, {_A}, {_A}, '
      f'{_A}, i8[::1], {_A}, i8[::1], {_M}, c16[::1], {_M}, {_M}, {_A}, {_A}, {_A}, {_A}, '
      f'{_M}, {_M}, {_M}, {_A}, {_A})', cache=True)
def controller_step(est, meas, ref, volt_out, ftc_out, ix, cc, ci, xs, kc, kst, kout, fc, ic,
                    fs, si, pre, buf, psi, M, PL, Theta, tmp, ppsi, pL, pPhi, pH, ppost, eo):
    """DriveController.step: FTC step, IOLC on the estimate, the eq. 43 voltage added and the
    total limited to |u| <= Vdc/sqrt(3), the FTC told what acts over the period. Returns 0, or
    an FTC event code (nothing of the step done after the FTC's saved progress)."""
    for j in range(5):
        xs[j] = est[ix[IX_EST + j]]
    y_a = meas[ix[IX_MEAS]]
    y_b = meas[ix[IX_MEAS + 1]]
    if si[F.SI_RESUME] == 0:
        # detection armed after a constant, non-zero flux reference for arm_delay
        phr = ref[ix[IX_REF + 3]]
        ci[CI_SETTLED] = ci[CI_SETTLED] + 1 if (ref[ix[IX_REF + 4]] == 0.0 and phr > 0.0) \
            else 0
        armed = ci[CI_SETTLED] > ci[CI_ARM_STEPS]
        code = F.ftc_step_a(y_a, y_b, meas[ix[IX_MEAS + 2]], xs, armed, fc, ic, fs, si, pre,
                            buf)
        if code != 0:
            return code
    F.ftc_step_b(y_a, y_b, fc, ic, fs, si, psi, M, PL, Theta, tmp, ppsi, pL, pPhi, pH, ppost,
                 eo)
    iolc_step(xs[0], xs[1], xs[2], xs[3], xs[4], ref[ix[IX_REF]], ref[ix[IX_REF + 1]],
              ref[ix[IX_REF + 2]], ref[ix[IX_REF + 3]], ref[ix[IX_REF + 4]],
              ref[ix[IX_REF + 5]], kc, kst, kout)
    u_a, u_b, _ = limit_voltage(kout[0] + fs[F.S_UAD_A], kout[1] + fs[F.S_UAD_B], cc[CC_U_MAX])
    F.ftc_hold(xs, u_a, u_b, fc, fs, si)
    volt_out[ix[IX_VOLT]] = u_a
    volt_out[ix[IX_VOLT + 1]] = u_b
    volt_out[ix[IX_VOLT + 2]] = 0.0
    F.ftc_values(ftc_out, ix, IX_FTC, fc, ic, fs, si)
    return 0
