"""The observers' scenario section: ``observers: {<name>: <that observer's params>}`` (no ROS).

One sub-section per registered observer (imftc_observers.registry), each optional (defaults:
the params class's); an unknown name is an error naming the registered ones. The full assembly
of every package's sections is ``imftc_bringup.scenario`` (docs/architecture.md, layers).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from imftc_common import scenario as S
from imftc_observers.registry import observer_types


def _observers(value):
    obs = value or {}
    if not isinstance(obs, dict):
        raise ValueError('observers: expected a mapping')
    types = observer_types()
    for k in obs:
        if k not in types:
            raise ValueError(f'observers.{k}: unknown observer (allowed: {", ".join(types)})')
    return {'observers': {name: S.build(t.params, obs.get(name), f'observers.{name}')
                          for name, t in types.items()}}


OBSERVERS = S.Section('observers', _observers)
SECTIONS = (*S.COMMON_SECTIONS, OBSERVERS)


@dataclass(frozen=True, kw_only=True)
class ObserverScenario(S.BaseScenario):
    """What an observer node reads of a scenario: ``observers[name]`` is that observer's
    validated params."""

    observers: Mapping[str, object]


# what this package's node modules give node_main to read their scenario with
load_scenario = S.node_loader(SECTIONS, ObserverScenario)
