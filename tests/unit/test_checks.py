"""The one finite-number check of the parameter validators (imftc_common.checks)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imftc_common.checks import finite_number, is_finite_number, positive
from imftc_control.ftc import FTCParams
from imftc_control.iolc import IOLCParams
from imftc_ev.driver import ReferenceParams
from imftc_common.vehicle_params import VehicleParams
from imftc_observers.ekf import EKFParams
from imftc_observers.luenberger import LOParams
from imftc_common.motor_params import MotorParams

BAD = (float('nan'), float('inf'), -float('inf'), True, '2.0', None, [1.0])


@pytest.mark.parametrize('v', (1, 2.5, -3.0, 0, np.float64(1.5), np.float32(1.5), np.int64(3)))
def test_finite_numbers_pass(v):
    assert is_finite_number(v) and finite_number(v, 'k') is v


@pytest.mark.parametrize('v', BAD)
def test_non_numbers_are_refused_naming_the_key(v):
    assert not is_finite_number(v)
    with pytest.raises(ValueError) as e:
        finite_number(v, 'motor.Rs', '> 0', positive)
    assert str(e.value) == f'motor.Rs: must be a finite number > 0, got {v!r}'


def test_condition_and_subject_in_the_message():
    with pytest.raises(ValueError, match=r'^observer.ekf.q: element 2 must be a finite number, '
                                         r'got -1.0$'):
        finite_number(-1.0, 'observer.ekf.q', ok=positive, what='element 2 ')


# every params class refuses each bad value with a one-line ValueError naming its key (never a
# TypeError from inside a check, e.g. math.isfinite('2.0'))
@pytest.mark.parametrize('cls, key, prefix', [
    (MotorParams, 'Rs', 'motor'), (MotorParams, 'f_v', 'motor'),
    (IOLCParams, 'Vdc', 'controller'), (VehicleParams, 'M_v', 'vehicle'),
    (ReferenceParams, 'phi_ref', 'driver'), (LOParams, 'k', 'observer.lo'),
    (LOParams, 'gamma_r', 'observer.lo'), (EKFParams, 'phi_min', 'observer.ekf'),
    (FTCParams, 'threshold', 'ftc'), (FTCParams, 'arm_delay', 'ftc')])
@pytest.mark.parametrize('v', BAD[:5])
def test_params_refuse_non_finite(cls, key, prefix, v):
    p = dataclasses.replace(cls(), **{key: v})
    with pytest.raises(ValueError, match=rf'^{prefix}\.{key}: .*got {v!r}$'):
        p.validate()
