"""The drive controller of one control period: FTC (eq. 39-43) + IOLC (eq. 19-30), or open loop.

``DriveController.step`` is the whole computation the controller node performs for sample k;
the monolithic simulator calls the very same method, which is what makes the two bitwise equal.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imftc_common.checks import is_finite_number
from imftc_control import controller_kernel as K
from imftc_control.ftc import FaultTolerance, FTCParams
from imftc_control.iolc import IOLC, IOLCParams

N_FTC_FIELDS = 16   # contract.FTC.fields (this core module does not import the ROS contract)


class DriveController:
    """IOLC on the observer's estimate, with the FTC's eq. 43 voltage added and limited.

    The total voltage is limited to the inverter's linear range |u| <= Vdc/sqrt(3) (SVPWM), so the
    eq. 43 compensation can never ask the plant for a voltage the inverter cannot give.
    """

    def __init__(self, motor, Ts: float, iolc: IOLCParams, ftc: FTCParams):
        self.iolc = IOLC(motor, Ts, iolc)
        self.ftc = FaultTolerance(ftc, Ts, motor.coefficients())
        self.u_max = iolc.Vdc / math.sqrt(3.0)
        ci = np.zeros(K.CI_LEN, np.int64)
        # detection is armed after arm_delay of constant, non-zero flux reference (CI_SETTLED)
        ci[K.CI_ARM_STEPS] = int(round(ftc.arm_delay / Ts))
        # the arrays of controller_kernel.controller_step after its positions (ix)
        self.core_args = (np.array([self.u_max]), ci, np.zeros(5), self.iolc._kc,
                          self.iolc._st, self.iolc._out, *self.ftc.kernel_args)
        ix = np.zeros(K.IX_LEN, np.int64)      # step()'s own order (the arguments' order)
        for base, n in ((K.IX_EST, 5), (K.IX_MEAS, 3), (K.IX_REF, 6), (K.IX_VOLT, 3),
                        (K.IX_FTC, N_FTC_FIELDS)):
            ix[base:base + n] = np.arange(n)
        self._args = (ix, *self.core_args)
        self._io = (np.zeros(5), np.zeros(3), np.zeros(6), np.zeros(3), np.zeros(N_FTC_FIELDS))

    def step(self, x_hat, i_pred, y, ref):
        """x_hat: 5 estimated states at t_k; i_pred: the observer's a-priori current (recorded,
        not used: see FaultTolerance); y: raw measured current (alpha, beta, zero sequence);
        ref = (omega_ref, d_omega_ref, dd_omega_ref, phi_ref, d_phi_ref, dd_phi_ref).
        Compiled: controller_kernel.controller_step."""
        v, _ = run_step(self._io, x_hat[:5], y, ref, self._args, self.event)
        u_a, u_b, _ = v.tolist()
        return u_a, u_b

    def event(self, code: int) -> None:
        """The Python work the kernel asked for before it resumes (the FTC's, rare)."""
        self.ftc.event(code)

    def ftc_values(self):
        """Values of the /control/ftc message, in contract.FTC.fields order: residual,
        detected, f_hat a/b, f_next a/b, d_next a/b, u_ad a/b, mode, phase (0 with FTC
        disabled), f1-f4_hz (ftc_kernel.ftc_values)."""
        return self.ftc.values()


def run_step(io, est, meas, ref, args, event):
    """One controller_step with its events (the calling convention's loop): est, meas, ref
    copied into io = (est, meas, ref, volt_out, ftc_out) arrays, the kernel called, event(code)
    run and the kernel called again while it returns an event code. Returns (volt, ftc)."""
    e, m, r, v, f = io
    e[:] = est
    m[:] = meas
    r[:] = ref
    code = K.controller_step(e, m, r, v, f, *args)
    while code:
        event(code)
        code = K.controller_step(e, m, r, v, f, *args)
    return v, f


@dataclass(frozen=True)
class OpenLoopParams:
    """``controller.open_loop``: balanced voltage u = A (cos wt, sin wt) (DOL start)."""

    amplitude: float = 311.0
    frequency_hz: float = 50.0

    def validate(self, prefix: str = 'controller.open_loop') -> None:
        if not (is_finite_number(self.amplitude) and self.amplitude >= 0):
            raise ValueError(f'{prefix}.amplitude: must be >= 0')
        if not (is_finite_number(self.frequency_hz) and self.frequency_hz >= 0):
            raise ValueError(f'{prefix}.frequency_hz: must be >= 0')



class OpenLoopSource:
    """Balanced voltage u = A (cos 2 pi f t, sin 2 pi f t) held over each period (DOL start).

    Same interface as DriveController so the node and the simulator do not branch on it.
    """

    def __init__(self, amplitude: float, frequency_hz: float, Ts: float):
        self.A = amplitude
        self.w = 2.0 * math.pi * frequency_hz
        self.Ts = Ts
        self.k = 0

    def step(self, x_hat, i_pred, y, ref):
        t = self.k * self.Ts
        self.k += 1
        return self.A * math.cos(self.w * t), self.A * math.sin(self.w * t)

    def ftc_values(self):
        return (0.0,) * N_FTC_FIELDS


@dataclass(frozen=True)
class ControllerMode:
    """A controller mode (scenario ``controller.mode``): its params class (sub-section
    ``controller.<name>``) and how to build it from the scenario (not in the paper)."""

    name: str
    params: type
    make: object          # (scn, params, Ts, ftc_enabled) -> controller with step/ftc_values


def _make_iolc(scn, params, Ts: float, ftc_enabled: bool):
    import dataclasses
    ftc = dataclasses.replace(scn.ftc, enabled=scn.ftc.enabled and ftc_enabled)
    return DriveController(scn.drive_model, Ts, params, ftc)


def _make_open_loop(scn, params, Ts: float, ftc_enabled: bool):
    return OpenLoopSource(params.amplitude, params.frequency_hz, Ts)


# The controller modes, registered once: the scenario schema (imftc_control.schema) and
# make_controller take them from here.
MODES = {m.name: m for m in (ControllerMode('iolc', IOLCParams, _make_iolc),
                             ControllerMode('open_loop', OpenLoopParams, _make_open_loop))}


def make_controller(scn, Ts: float, ftc_enabled: bool = True):
    """The controller a scenario asks for (IOLC+FTC, or the open-loop source)."""
    mode = MODES[scn.controller_mode]
    return mode.make(scn, scn.controller[mode.name], Ts, ftc_enabled)
