"""The EV package's scenario section: ``reference`` (the driver; no ROS).

The vehicle and the load are shared sections (imftc_common.scenario: the plant, the observers
and the controller need the wheel inertia). The full assembly is ``imftc_bringup.scenario``.
"""
from __future__ import annotations

from dataclasses import dataclass

from imftc_common import scenario as S
from imftc_ev.driver import ReferenceParams

REFERENCE = S.params_section('reference', ReferenceParams)
SECTIONS = (*S.COMMON_SECTIONS, REFERENCE)


@dataclass(frozen=True, kw_only=True)
class EVScenario(S.BaseScenario):
    """What the EV node reads of a scenario."""

    reference: ReferenceParams


# what this package's node modules give node_main to read their scenario with
load_scenario = S.node_loader(SECTIONS, EVScenario)
