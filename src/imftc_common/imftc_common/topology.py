"""The graph's topology, written once: roles, their inputs and outputs, the node instances.

Everything that depends on who talks to whom is derived from the tables below:

* each lockstep node's subscriptions and publications (``Lockstep`` is built from its ``Role``);
* the start-up barrier's expectations: how many subscribers each publication must have matched
  before the first step (``expected_subscribers``), and which nodes the run's source waits for
  (``wait_ready``);
* the process list of ``run_graph.sh`` and its placements (``placement``): which node instances
  run together in one process (composition) and which alone.

A role is what a node computes (plant, fault injector, ...); an instance is a named node of the
running graph (``observer_lo`` and ``observer_ekf`` are two instances of the observer role). The
recorder subscribes to every contract topic. No ROS import: the tables are plain data, shared by
the nodes, the launcher and the tests.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from imftc_common import contract as C


@dataclass(frozen=True)
class Input:
    """One input of a lockstep node: a topic and its lag in steps.

    The lag says which step a message belongs to: the voltage stamped k-1 is an input of the
    plant's step k (lag 1). For k < lag the input is all zeros (nothing has been applied yet).
    ``single_publisher``: lock onto one publisher and refuse the topic as a whole when a second
    one appears (every input but the estimate, which comes from whichever observer is active).
    """
    topic: C.Topic
    lag: int = 0
    single_publisher: bool = True

    @property
    def initial(self) -> tuple:
        return (0.0,) * len(self.topic.fields)


@dataclass(frozen=True)
class Role:
    """What a node computes: its inputs and outputs (and the module that implements it)."""
    name: str
    module: str                     # python module with setup(node, scn) (and NodeClass)
    inputs: tuple = ()
    outputs: tuple = ()
    source: bool = False            # sends step 0 once every other node is ready


@dataclass(frozen=True)
class Instance:
    """A node of the running graph: its name, its role and its role parameters."""
    name: str
    role: Role
    params: dict = field(default_factory=dict)


PLANT = Role('plant', 'imftc_plant.plant_node',
             (Input(C.VOLTAGE, lag=1), Input(C.LOAD_TORQUE, lag=1)),
             (C.CLOCK, C.MOTOR_STATE), source=True)
FAULT_INJECTOR = Role('fault_injector', 'imftc_plant.fault_injector_node',
                      (Input(C.MOTOR_STATE),), (C.CURRENT_MEASURED, C.FAULT_TRUTH))
EV = Role('ev', 'imftc_ev.ev_node', (Input(C.MOTOR_STATE),),
          (C.LOAD_TORQUE, C.EV_STATE, C.REFERENCE))
CONTROLLER = Role('controller', 'imftc_control.controller_node',
                  (Input(C.ESTIMATE, single_publisher=False), Input(C.CURRENT_MEASURED),
                   Input(C.REFERENCE)),
                  (C.VOLTAGE, C.FTC))
# Both observers follow the inputs (the standby one to take over at a step boundary); only the
# active one publishes the estimate. The hand-over topic is not part of the lockstep.
OBSERVER = Role('observer', 'imftc_observers.observer_node',
                (Input(C.CURRENT_MEASURED), Input(C.VOLTAGE, lag=1), Input(C.FTC, lag=1)),
                (C.ESTIMATE,))
RECORDER = Role('recorder', 'imftc_bringup.recorder_node',
                tuple(Input(t) for t in C.ALL_TOPICS))

ROLES = {r.name: r for r in (PLANT, FAULT_INJECTOR, EV, CONTROLLER, OBSERVER, RECORDER)}

# The full graph, in start order (the recorder first, so that it is ready when the rest is).
GRAPH = (Instance('recorder', RECORDER), Instance('plant', PLANT),
         Instance('fault_injector', FAULT_INJECTOR), Instance('ev', EV),
         Instance('controller', CONTROLLER),
         *(Instance(f'observer_{o}', OBSERVER, {'observer': o}) for o in C.OBSERVER_NAMES))
BY_NAME = {i.name: i for i in GRAPH}


def subscribers(topic_name: str, graph=GRAPH) -> tuple:
    """The instances of `graph` that subscribe to `topic_name`."""
    return tuple(i.name for i in graph if any(inp.topic.name == topic_name
                                               for inp in i.role.inputs))


def expected_subscribers(role: Role, graph=GRAPH) -> dict:
    """Per output of `role`: how many subscribers it must have matched before step 0."""
    return {t.name: len(subscribers(t.name, graph)) for t in role.outputs}


def source(graph=GRAPH) -> Instance:
    (src,) = [i for i in graph if i.role.source]
    return src


def wait_ready(graph=GRAPH) -> tuple:
    """The nodes the run's source waits for at the start-up barrier: all the others."""
    src = source(graph)
    return tuple(i.name for i in graph if i is not src)


class PlacementError(ValueError):
    """A placement that does not name the graph's nodes correctly."""


def placement(spec: str, graph=GRAPH) -> list:
    """Groups of instance names, one group per process.

    ``all``: every node in one process; ``none``: one process per node; otherwise groups
    separated by ``,`` of node names joined by ``+``, e.g.
    ``plant+fault_injector+ev,observer_lo+observer_ekf+controller,recorder``. A node the spec
    does not name runs in a process of its own; a node named twice or an unknown name is an
    error. Groups keep the graph's start order (recorder first).
    """
    names = [i.name for i in graph]
    spec = spec.strip()
    if spec == 'all':
        return [names]
    if spec == 'none':
        return [[n] for n in names]
    groups, seen = [], set()
    for part in spec.split(','):
        members = [m.strip() for m in part.split('+')]
        if not part.strip() or not all(members):
            raise PlacementError(f"placement '{spec}': empty group or node name")
        for m in members:
            if m not in names:
                raise PlacementError(f"placement: unknown node '{m}' "
                                     f"(nodes: {', '.join(names)})")
            if m in seen:
                raise PlacementError(f"placement: node '{m}' is in two groups")
            seen.add(m)
        groups.append(members)
    groups += [[n] for n in names if n not in seen]
    order = {n: j for j, n in enumerate(names)}
    groups = [sorted(g, key=order.get) for g in groups]
    return sorted(groups, key=lambda g: order[g[0]])
