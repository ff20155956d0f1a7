"""The graph's topology table and the facts derived from it (no ROS)."""
from __future__ import annotations

import pytest

from imftc_common import contract as C
from imftc_common import topology as T

# one observer node per registered observer (imftc_observers.registry), in its order
OBSERVERS = [f'observer_{o}' for o in C.OBSERVER_NAMES]
NODES = ['recorder', 'plant', 'fault_injector', 'ev', 'controller', *OBSERVERS]


def test_subscribers_derived_from_the_inputs():
    # the who-subscribes-to-what of the paper's loop (step k: plant -> injector -> observer ->
    # controller -> plant; EV on the shaft speed), recorder on everything, standby observer on
    # the observer inputs but not on the estimate
    expect = {
        C.CLOCK: {'recorder'},
        C.MOTOR_STATE: {'fault_injector', 'ev', 'recorder'},
        C.CURRENT_MEASURED: {*OBSERVERS, 'controller', 'recorder'},
        C.FAULT_TRUTH: {'recorder'},
        C.ESTIMATE: {'controller', 'recorder'},
        C.VOLTAGE: {'plant', *OBSERVERS, 'recorder'},
        C.FTC: {*OBSERVERS, 'recorder'},
        C.REFERENCE: {'controller', 'recorder'},
        C.LOAD_TORQUE: {'plant', 'recorder'},
        C.EV_STATE: {'recorder'},
    }
    assert {t: set(T.subscribers(t.name)) for t in C.ALL_TOPICS} == expect
    assert T.expected_subscribers(T.PLANT) == {C.CLOCK.name: 1, C.MOTOR_STATE.name: 3}
    n = len(OBSERVERS)
    assert n >= 2 and {'observer_lo', 'observer_ekf'} <= set(OBSERVERS)
    assert T.expected_subscribers(T.CONTROLLER) == {C.VOLTAGE.name: 2 + n, C.FTC.name: 1 + n}


def test_every_topic_has_one_producer_and_the_source_waits_for_all_others():
    producers = {}
    for inst in T.GRAPH:
        for t in inst.role.outputs:
            producers.setdefault(t.name, set()).add(inst.role.name)
    assert {n: len(p) for n, p in producers.items()} == {t.name: 1 for t in C.ALL_TOPICS}
    assert T.source().name == 'plant'
    assert sorted(T.wait_ready()) == sorted(n for n in NODES if n != 'plant')
    # lagged inputs (what closes the loop) start at zero, with the topic's field count
    assert [(i.topic, i.lag, i.initial) for i in T.PLANT.inputs] == [
        (C.VOLTAGE, 1, (0.0, 0.0, 0.0)), (C.LOAD_TORQUE, 1, (0.0,))]


def test_placements():
    assert T.placement('all') == [NODES]
    assert T.placement('none') == [[n] for n in NODES]
    groups = T.placement('plant+fault_injector+ev,observer_lo+observer_ekf+controller,recorder')
    rest = [[o] for o in OBSERVERS if o not in ('observer_lo', 'observer_ekf')]
    # groups keep the graph's start order (the observers in registry order)
    assert groups == [['recorder'], ['plant', 'fault_injector', 'ev'],
                      ['controller'] + [o for o in OBSERVERS if o in ('observer_lo',
                                                                      'observer_ekf')],
                      *rest]
    # nodes a spec does not name run alone
    assert T.placement('plant+ev') == [['recorder'], ['plant', 'ev'], ['fault_injector'],
                                       ['controller'], *[[o] for o in OBSERVERS]]


@pytest.mark.parametrize('spec, message', [
    ('plant+lidar', "unknown node 'lidar'"),
    ('plant+ev,ev', "node 'ev' is in two groups"),
    ('plant++ev', 'empty group or node name'),
    ('plant,', 'empty group or node name'),
])
def test_bad_placements_name_the_problem(spec, message):
    with pytest.raises(T.PlacementError, match=message):
        T.placement(spec)
