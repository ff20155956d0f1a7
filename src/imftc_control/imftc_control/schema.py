"""The controller's scenario sections: ``controller`` and ``ftc`` (no ROS).

``controller: {mode: <name>, <name>: <that mode's params>, ...}`` with one optional sub-section
per registered mode (imftc_control.controller.MODES: iolc, open_loop); ``ftc``: FTCParams. The
full assembly of every package's sections is ``imftc_bringup.scenario``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from imftc_common import scenario as S
from imftc_control.controller import MODES
from imftc_control.ftc import FTCParams


def _controller(value):
    ctrl = value or {}
    if not isinstance(ctrl, dict):
        raise ValueError('controller: expected a mapping')
    keys = ('mode', *MODES)
    for k in ctrl:
        if k not in keys:
            raise ValueError(f'controller.{k}: unknown key (allowed: {", ".join(keys)})')
    mode = ctrl.get('mode', 'iolc')
    if mode not in MODES:
        names = [repr(m) for m in MODES]
        raise ValueError(f"controller.mode: expected {', '.join(names[:-1])} or {names[-1]}, "
                         f'got {mode!r}')
    return {'controller_mode': mode,
            'controller': {m.name: S.build(m.params, ctrl.get(m.name), f'controller.{m.name}')
                           for m in MODES.values()}}


CONTROLLER = S.Section('controller', _controller)
FTC = S.params_section('ftc', FTCParams)
SECTIONS = (*S.COMMON_SECTIONS, CONTROLLER, FTC)


@dataclass(frozen=True, kw_only=True)
class ControlScenario(S.BaseScenario):
    """What the controller reads of a scenario: the mode, every mode's params, the FTC's."""

    controller_mode: str
    controller: Mapping[str, object]
    ftc: FTCParams


# what this package's node modules give node_main to read their scenario with
load_scenario = S.node_loader(SECTIONS, ControlScenario)
