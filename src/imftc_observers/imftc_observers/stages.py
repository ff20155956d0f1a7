"""Per-sample computation of an observer node (no ROS): FTC-corrected measurement -> estimate."""
from __future__ import annotations

from imftc_observers.base import make_observer


class ObserverStage:
    """From measured(k), voltage(k-1), ftc(k-1): the /observer/estimate values of step k.

    The FTC record of step k-1 carries the predicted sensor fault for step k (measurement
    correction) and the dynamics-fault estimate used over [t_k-1, t_k] (so the observer's model
    matches the eq. 43-compensated plant); both are zero until the FTC has detected a fault.
    """

    def __init__(self, scn, name: str):
        cfg = scn.lo if name == 'lo' else scn.ekf
        self.obs = make_observer(name, scn.drive_model, scn.run.Ts, cfg)
        self.name = self.obs.name

    def step(self, meas, volt_prev, ftc_prev):
        o = self.obs
        o.hold_resistance = ftc_prev[1] > 0.5          # FTC 'detected' (Observer docstring)
        o.step(meas[0] - ftc_prev[4], meas[1] - ftc_prev[5], volt_prev[0], volt_prev[1],
               ftc_prev[6], ftc_prev[7])
        x = o.x_hat
        return (x[0], x[1], x[2], x[3], x[4], o.i_pred[0], o.i_pred[1])

    def reset(self, est) -> None:
        """Bumpless take-over: continue from another observer's last published estimate."""
        self.obs.reset(est[:5])
