"""The plant's scenario sections: ``parameter_change`` and ``faults`` (no ROS).

The plant and the fault injector read these and the shared sections of
``imftc_common.scenario``; the full assembly of every package's sections is
``imftc_bringup.scenario`` (docs/architecture.md, layers).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

from imftc_common import scenario as S
from imftc_common.checks import is_finite_number
from imftc_plant.faults import (DynamicsFault, SensorFault, parse_dynamics_faults,
                                 parse_sensor_faults)


@dataclass(frozen=True)
class ParameterChange:
    """Section ``parameter_change``: Rs, Rr scaled by the factors for start <= t < end."""

    start: float = math.inf
    end: float = math.inf
    Rs_factor: float = 1.0
    Rr_factor: float = 1.0

    def validate(self, prefix: str = 'parameter_change') -> None:
        if self.end < self.start:
            raise ValueError(f'{prefix}.end: must be >= start')
        for k in ('Rs_factor', 'Rr_factor'):
            v = getattr(self, k)
            if not (is_finite_number(v) and v > 0):
                raise ValueError(f'{prefix}.{k}: must be > 0, got {v!r}')

    def factors(self, t: float):
        if self.start <= t < self.end:
            return self.Rs_factor, self.Rr_factor
        return 1.0, 1.0


def _faults(value):
    """Section ``faults``: ``sensor: [...]`` and ``dynamics: [...]`` (imftc_plant.faults)."""
    faults = value or {}
    if not isinstance(faults, dict):
        raise ValueError('faults: expected a mapping with keys sensor, dynamics')
    for k in faults:
        if k not in ('sensor', 'dynamics'):
            raise ValueError(f'faults.{k}: unknown key (allowed: sensor, dynamics)')
    return {'sensor_faults': parse_sensor_faults(faults.get('sensor') or []),
            'dynamics_faults': parse_dynamics_faults(faults.get('dynamics') or [])}


PARAMETER_CHANGE = S.params_section('parameter_change', ParameterChange)
FAULTS = S.Section('faults', _faults)
SECTIONS = (*S.COMMON_SECTIONS, PARAMETER_CHANGE, FAULTS)


@dataclass(frozen=True, kw_only=True)
class PlantScenario(S.BaseScenario):
    """What the plant and the fault injector read of a scenario."""

    parameter_change: ParameterChange
    sensor_faults: Tuple[SensorFault, ...]
    dynamics_faults: Tuple[DynamicsFault, ...]


# what this package's node modules give node_main to read their scenario with
load_scenario = S.node_loader(SECTIONS, PlantScenario)
