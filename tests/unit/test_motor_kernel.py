"""The compiled plant integration (imftc_plant.motor_kernel) against motor.rk4_step.

Same expressions in the same order, numba without fastmath: the result must be bitwise equal
to the readable Python RK4 (the plant's state is the oracle's ground truth, so a last-bit drift
here would change every bag).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from imftc_common.motor_params import MotorParams
from imftc_plant.motor import InductionMotor, rk4_step

MOTOR = MotorParams()
TS = 200e-6


@pytest.mark.parametrize('n_sub', [1, 2, 3])
def test_step_bitwise_equals_python_rk4(n_sub):
    rng = np.random.default_rng(21)
    m = InductionMotor(MOTOR, n_sub=n_sub)
    x_ref = list(m.x)
    for k in range(3000):
        if k % 500 == 250:                   # resistance change (paper section 6)
            f = 1.0 + 0.5 * rng.random()
            m.set_resistance_factors(f, f * 0.9)
        u = 311.0 * math.cos(2 * math.pi * 50 * k * TS), 311.0 * math.sin(2 * math.pi * 50 * k * TS)
        T_L, f1, f2 = rng.normal(0, 3), rng.normal(0, 20), rng.normal(0, 20)
        x = m.step(u[0], u[1], T_L, TS, f1, f2)
        for _ in range(n_sub):
            x_ref = rk4_step(m.coeffs, x_ref, u[0], u[1], T_L, TS / n_sub, f1, f2)
        assert x == x_ref, k
        assert x is m.x
    assert x_ref[4] > 10.0          # the machine accelerated: the test covered a real run
    assert 0.0 <= x_ref[5] < 2 * math.pi


def test_state_replaced_from_outside_is_used():
    m = InductionMotor(MOTOR)
    m.step(300.0, 0.0, 0.0, TS)
    m.x = [1.0, -2.0, 0.3, 0.1, 50.0, 6.2]
    want = list(m.x)
    for _ in range(2):
        want = rk4_step(m.coeffs, want, 100.0, 50.0, 1.0, TS / 2)
    assert m.step(100.0, 50.0, 1.0, TS) == want
