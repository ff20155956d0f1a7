"""The compiled IOLC law (imftc_control.iolc_kernel) against the paper's equations written
with iolc.lie_derivatives (eq. 19-25, corrected) and eq. 28-30.

Not bitwise: lie_derivatives groups f_v/J differently (the controller precomputes f_v/J), so
the reference agrees to rounding, 1e-9 relative to the voltage scale (terms up to 1e7 V/s^2
cancel in v - L). Bitwise equality with the former Python law is checked by the bags
(the closed loop's voltage is recorded).
"""
from __future__ import annotations

import math

import numpy as np

from imftc_control.iolc import IOLC, IOLCParams, lie_derivatives
from imftc_common.motor_params import MotorParams

MOTOR = MotorParams()
TS = 200e-6


def _reference(ctrl, x, ref, z_phi, z_w):
    """u of eq. 28 (E^-1 (v - L_f^2 h)), v of eq. 29-30 + integral, ZOH rotation."""
    c = ctrl.coeffs
    p = ctrl.params
    y1, y2, dy1, dy2, L1, L2, E11, E12, E21, E22 = lie_derivatives(c, *x[:5])
    w_ref, dw_ref, ddw_ref, phr, dphr, ddphr = ref
    (k2p, k1p, k0p), (k2w, k1w, k0w) = p.gains()
    v1 = 2 * (dphr ** 2 + phr * ddphr) + k2p * (2 * phr * dphr - dy1) + k1p * (phr ** 2 - y1) \
        + k0p * z_phi
    v2 = ddw_ref + k2w * (dw_ref - dy2) + k1w * (w_ref - y2) + k0w * z_w
    u = np.linalg.solve([[E11, E12], [E21, E22]], [v1 - L1, v2 - L2])
    th = 0.5 * TS * (c.p * x[4] + c.a4 * (x[1] * x[2] - x[0] * x[3]) / y1)
    return (math.cos(th) * u[0] - math.sin(th) * u[1], math.sin(th) * u[0] + math.cos(th) * u[1])


def test_law_equals_paper_equations():
    rng = np.random.default_rng(8)
    ctrl = IOLC(MOTOR, TS, IOLCParams())
    n_checked = 0
    for _ in range(500):
        phi = rng.uniform(0.5, 1.0)
        ang = rng.uniform(0, 2 * math.pi)
        x = (rng.normal(0, 3), rng.normal(0, 3), phi * math.cos(ang), phi * math.sin(ang),
             rng.normal(0, 100))
        ref = (x[4] + rng.normal(0, 2), rng.normal(0, 5), 0.0, 0.8, 0.0, 0.0)
        ctrl.reset()
        ctrl.buildup = False
        z = (rng.normal(0, 1e-3), rng.normal(0, 1e-2))
        ctrl.z_phi, ctrl.z_w = z
        u = ctrl.step(x, ref)
        if ctrl.saturated:
            assert math.hypot(*u) <= ctrl.Vmax * (1 + 1e-12)
            continue
        ua, ub = _reference(ctrl, x, ref, *z)
        assert abs(u[0] - ua) + abs(u[1] - ub) <= 1e-9 * max(1.0, math.hypot(ua, ub))
        # integral action: z += Ts e (not saturated)
        assert ctrl.z_phi == z[0] + TS * (0.8 * 0.8 - (x[2] ** 2 + x[3] ** 2))
        assert ctrl.z_w == z[1] + TS * (ref[0] - x[4])
        n_checked += 1
    assert n_checked > 200              # most draws are inside the voltage limit
