"""The full scenario: every package's sections, assembled at the top (docs/architecture.md).

Sections (all but ``scenario`` optional, defaults are the paper's), and who declares them:
  scenario, motor, load, vehicle:  imftc_common.scenario (shared by every package)
  parameter_change, faults:        imftc_plant.schema (Rs/Rr change; sensor and eq. 1 faults)
  reference:                       imftc_ev.schema (the driver)
  controller, ftc:                 imftc_control.schema (modes iolc | open_loop; FTCParams)
  observers:                       imftc_observers.schema (one sub-section per registered
                                   observer: lo, ekf, mras)

The launcher, the simulator and the tools validate the whole file here (an unknown section is
an error); a node reads its own package's sections (``<package>.schema.load_scenario``).
"""
from __future__ import annotations

from dataclasses import dataclass

from imftc_common import scenario as S
from imftc_common.scenario import ScenarioError  # noqa: F401  (what load/parse raise)
from imftc_control.schema import ControlScenario
from imftc_control.schema import SECTIONS as CONTROL
from imftc_ev.schema import SECTIONS as EV
from imftc_ev.schema import EVScenario
from imftc_observers.schema import SECTIONS as OBSERVERS
from imftc_observers.schema import ObserverScenario
from imftc_plant.schema import SECTIONS as PLANT
from imftc_plant.schema import PlantScenario

# validation (and error-message) order of the sections
ORDER = ('scenario', 'motor', 'parameter_change', 'load', 'vehicle', 'reference', 'faults',
         'controller', 'observers', 'ftc')
_ALL = {s.key: s for s in (*PLANT, *EV, *CONTROL, *OBSERVERS)}
assert set(_ALL) == set(ORDER), sorted(set(_ALL) ^ set(ORDER))
SECTIONS = tuple(_ALL[k] for k in ORDER)


@dataclass(frozen=True, kw_only=True)
class Scenario(PlantScenario, EVScenario, ControlScenario, ObserverScenario):
    """A validated scenario with every package's sections (the simulator's, the launcher's)."""


def parse(data, path: str = '<scenario>') -> Scenario:
    """Validate a scenario mapping. Raises ScenarioError('<file>: <key>: <reason>')."""
    return S.parse(data, path, SECTIONS, Scenario)


def load(path) -> Scenario:
    """Read and validate a scenario file. Missing file / bad YAML -> ScenarioError (one line)."""
    return S.load(path, SECTIONS, Scenario)


def load_for(prog: str, path, default: str):
    """A benchmark's scenario: ``path``, or ``default`` (ros_ws/scenarios/<name>) of the
    checkout. None after printing '<prog>: <error>' (the caller exits 2)."""
    import os
    import sys
    if not path:
        root = os.environ.get('IMFTC_ROOT') or os.path.abspath(
            os.path.join(os.path.dirname(__file__), '..', '..', '..'))
        path = os.path.join(root, 'ros_ws', 'scenarios', default)
    try:
        return load(path)
    except ScenarioError as e:
        print(f'{prog}: {e}', file=sys.stderr)
        return None


load_scenario = load    # node_main's loader for the bringup nodes (the recorder)
