"""The drive controller of one control period: FTC (eq. 39-43) + IOLC (eq. 19-30), or open loop.

``DriveController.step`` is the whole computation the controller node performs for sample k;
the monolithic simulator calls the very same method, which is what makes the two bitwise equal.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from imftc_common.checks import is_finite_number
from imftc_control.ftc import FaultTolerance, FTCParams
from imftc_control.iolc import IOLC, IOLCParams, limit_voltage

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
        self._arm_steps = int(round(ftc.arm_delay / Ts))
        self._settled = 0            # steps with a constant, non-zero flux reference

    def step(self, x_hat, i_pred, y, ref):
        """x_hat: 5 estimated states at t_k; i_pred: the observer's a-priori current (recorded,
        not used: see FaultTolerance); y: raw measured current."""
        # ref = (omega_ref, d_omega_ref, dd_omega_ref, phi_ref, d_phi_ref, dd_phi_ref)
        self._settled = self._settled + 1 if (ref[4] == 0.0 and ref[3] > 0.0) else 0
        ftc = self.ftc.step(y[0], y[1], x_hat, self._settled > self._arm_steps, y[2])
        u_a, u_b = self.iolc.step(x_hat, ref)
        u_a, u_b, _ = limit_voltage(u_a + ftc.u_ad[0], u_b + ftc.u_ad[1], self.u_max)
        ftc.hold(x_hat, u_a, u_b)
        return u_a, u_b

    def ftc_values(self):
        """Values of the /control/ftc message, in contract.FTC.fields order."""
        f = self.ftc
        return (f.residual, 1.0 if f.detected else 0.0, f.f_hat[0], f.f_hat[1],
                f.f_next[0], f.f_next[1], f.d_next[0], f.d_next[1], f.u_ad[0], f.u_ad[1],
                float(f.mode), float(f.phase if f.params.enabled else 0)) + f.identified_hz(4)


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
