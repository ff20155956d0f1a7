"""Per-sample computation of the controller node (no ROS): FTC + IOLC, or the open-loop source."""
from __future__ import annotations

from imftc_control.controller import make_controller


class ControllerStage:
    """From estimate(k), measured(k), reference(k): voltage(k) and the FTC record(k)."""

    def __init__(self, scn, ftc_enabled: bool = True):
        self.ctrl = make_controller(scn, scn.run.Ts, ftc_enabled)

    def step(self, est, meas, ref):
        """est: /observer/estimate values (5 states + a-priori current), meas: measured current."""
        u_a, u_b = self.ctrl.step(est, (est[5], est[6]), meas, ref)
        return (u_a, u_b, 0.0), self.ctrl.ftc_values()
