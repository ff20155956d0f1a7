"""The node graph, with real node processes (issue: ROS 2 node graph)."""
from __future__ import annotations

import re
import signal
import subprocess
import time

import pytest

from conftest import (SMOKE, STOP_BOUND, alive, graph_processes, group_log, node_exe,
                      plant_progress, script, wait_until)

from imftc_common import contract as C
from imftc_common.bag import BagReader

N_SMOKE = 5000          # smoke.yaml: 1 s at Ts = 200 us -> steps 0..5000


def run_sim(tmp_path, observer='ekf', scenario=SMOKE, ftc=True):
    out = tmp_path / f'sim_{observer}.mcap'
    args = ['python', '-m', 'imftc_bringup.sim', '--scenario', str(scenario), '--observer',
            observer, '--out', str(out), '--quiet'] + ([] if ftc else ['--no-ftc'])
    subprocess.run(args, check=True, timeout=300)
    return out


GROUPS = 'plant+fault_injector+ev,observer_lo+observer_ekf+controller,recorder'


@pytest.mark.parametrize('placement', ['all', 'none', GROUPS])
def test_smoke_graph_equals_monolithic_simulator(procs, tmp_path, placement):
    bag = tmp_path / 'graph.mcap'
    g = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                  '--observer', 'ekf', '--out', bag, '--placement', placement])
    assert g.wait(timeout=300) == 0, g.text()
    sim = run_sim(tmp_path)
    # Same stages, same inputs, same order, exact codec, canonical step order: same bytes,
    # wherever the nodes run.
    assert bag.read_bytes() == sim.read_bytes()
    if placement != 'all':
        return   # the readers below decode the same bytes
    r = BagReader(bag)
    assert r.counts() == {t.name: N_SMOKE + 1 for t in C.ALL_TOPICS}
    # independent strict readers decode every message
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as ar:
        n = sum(1 for c, _t, raw in ar.messages() if ar.deserialize(raw, c.msgtype) is not None)
    assert n == (N_SMOKE + 1) * len(C.ALL_TOPICS)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(bag, 'rb') as f:
        m = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages())
    assert m == n


def slow_graph(procs, tmp_path, observer='lo', realtime='0.05', name='run_graph',
               placement='all', extra=()):
    """A graph paced to 1/20 of real time (20 s for smoke.yaml): long enough to act on it."""
    bag = tmp_path / f'{name}.mcap'
    env = dict(procs.env, IMFTC_PROGRESS_PERIOD='0.2')
    g = procs.start(name, ['bash', script('run_graph.sh'), '--scenario', SMOKE, '--observer',
                           observer, '--out', bag, '--realtime', realtime,
                           '--placement', placement, *extra], env=env)
    return g, bag, lambda: plant_progress(group_log(bag, 'plant'))


def assert_finalised_prefix(bag):
    """A finalised bag (summary, indexes) holding steps 0..K-1 of every topic, K > 0."""
    r = BagReader(bag)
    counts = r.counts()
    k_last = min(counts.values())
    assert 0 < k_last < N_SMOKE + 1
    steps = {}
    for topic, _ty, stamp, _data in r.messages():
        steps.setdefault(topic, []).append(stamp)
    Ts_ns = 200_000
    for topic, stamps in steps.items():
        assert stamps[:k_last] == [k * Ts_ns for k in range(k_last)], topic


@pytest.mark.parametrize('placement, victim, named', [
    ('none', 'observer_lo', r"node 'observer_lo' was killed by SIGKILL"),
    (GROUPS, 'observer_lo',
     r'process holding nodes controller, observer_ekf, observer_lo was killed by SIGKILL'),
])
def test_killed_process_stops_the_run_and_leaves_a_readable_bag(procs, tmp_path, placement,
                                                                 victim, named):
    # (the active observer's process killed alone fails over by default: tests/graph/
    # test_failover.py; here the run must stop)
    g, bag, progress = slow_graph(procs, tmp_path, placement=placement, extra=['--no-failover'])
    wait_until(lambda: progress() > 0.1, 120, 'the run to reach t = 0.1 s')
    (pid,) = [p for p, nodes in graph_processes(g.pid).items() if victim in nodes]
    import os
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    rc = g.wait(timeout=30)
    dt = time.monotonic() - t0
    assert dt < STOP_BOUND, f'run_graph took {dt:.1f} s to stop (hung?)'
    assert rc != 0
    assert re.search(named, g.text()), g.text()
    # the recorder was stopped cleanly: a finalised bag with every complete step
    assert_finalised_prefix(bag)


def test_one_composed_node_failing_stops_the_run_and_names_it(procs, tmp_path, ros_env):
    """A second publisher on /ev/load_torque (which only the plant takes, besides the recorder)
    makes the plant, composed with every other node, stop: the process exits 1 naming the
    plant, run_graph stops, the bag is finalised."""
    g, bag, progress = slow_graph(procs, tmp_path, placement='all')
    wait_until(lambda: progress() > 0.1, 120, 'the run to reach t = 0.1 s')
    peer = Peer(int(ros_env['ROS_DOMAIN_ID']), neighbours=False)
    try:
        # matching a second writer is enough: the plant refuses /ev/load_torque as a whole at
        # its next message on it, whatever the intruder would send
        peer.publisher(C.LOAD_TORQUE)
        assert g.wait(timeout=30) == 1
        assert re.search(r"process holding nodes recorder, plant, .* exited with code 1: plant: "
                         r'Intrusion: second publisher on /ev/load_torque', g.text()), g.text()
    finally:
        peer.close()
    assert_finalised_prefix(bag)


# one observer node per registered observer; GROUPS names lo and ekf, the others run alone
OBSERVER_NODES = [f'observer_{o}' for o in C.OBSERVER_NAMES]
NODES = ['recorder', 'plant', 'fault_injector', 'ev', 'controller', *OBSERVER_NODES]


@pytest.mark.parametrize('placement, n_proc', [('all', 1), ('none', len(NODES)),
                                               (GROUPS, 3 + len(NODES) - 7)])
def test_sigint_stops_every_node_and_finalises_the_bag(procs, tmp_path, placement,
                                                                   n_proc):
    g, bag, progress = slow_graph(procs, tmp_path, placement=placement)
    wait_until(lambda: progress() > 0.05, 120, 'the run to start')
    held = graph_processes(g.pid)
    assert len(held) == n_proc, held
    assert sorted(n for nodes in held.values() for n in nodes) == sorted(NODES)
    g.signal(signal.SIGINT)
    t0 = time.monotonic()
    rc = g.wait(timeout=30)
    assert time.monotonic() - t0 < STOP_BOUND
    assert rc == 130
    assert not alive(list(held)), 'node processes left running'
    r = BagReader(bag)          # finalised: summary and indexes present (no truncated mode)
    assert min(r.counts().values()) > 0


def test_runtime_swap_every_step_once_and_bounded_speed_deviation(procs, tmp_path):
    import numpy as np
    from imftc_bringup.report import load_run
    g, bag, progress = slow_graph(procs, tmp_path, observer='lo', realtime='0.1')
    wait_until(lambda: progress() > 0.5, 120, 'the run to reach t = 0.5 s')
    sw = subprocess.run(['bash', script('swap_observer.sh'), 'ekf'], env=procs.env,
                        capture_output=True, text=True, timeout=60)
    assert sw.returncode == 0, sw.stderr
    k0 = int(re.search(r'lo -> ekf at step (\d+)', sw.stdout).group(1))
    assert g.wait(timeout=300) == 0, g.text()
    frames = []
    stamps = []
    dec = C.codec(C.ESTIMATE)
    for _t, _ty, stamp, data in BagReader(bag).messages([C.ESTIMATE.name]):
        stamps.append(stamp)
        frames.append(dec.decode(data)[2])
    assert stamps == [k * 200_000 for k in range(N_SMOKE + 1)]      # every step exactly once
    assert frames == ['lo'] * k0 + ['ekf'] * (N_SMOKE + 1 - k0)     # named by its maker
    # Bumpless: over the 50 ms after the swap the real speed stays within 0.5 rad/s (1.7 % of
    # the 30 rad/s reference) of the same run without a swap (the simulator with LO). The EKF
    # starts from the LO's last estimate and within a few ms moves to its own, which differs by
    # the LO's estimation error (up to ~1.4 rad/s on this ramp, measured); the speed loop
    # (lambda_w = 40 1/s) and the drive-train inertia pass a fraction of it: 0.01-0.14 rad/s
    # measured, depending on where in the ramp the swap lands.
    # Afterwards the swap must not make tracking worse than either observer alone in the same
    # window (10 % + 0.05 rad/s margin for the different noise realisation of the filters).
    run = load_run(bag)
    lo = load_run(run_sim(tmp_path, 'lo'))
    ekf = load_run(run_sim(tmp_path, 'ekf'))
    w = slice(k0, k0 + 250)
    bump = np.abs(run['omega'][w] - lo['omega'][w]).max()
    assert bump < 0.5, f'speed deviation in the 50 ms after the swap: {bump:.4f} rad/s'
    after = slice(k0, None)

    def track(r):
        return np.abs(r['omega_ref'][after] - r['omega'][after]).max()
    bound = 1.1 * max(track(lo), track(ekf)) + 0.05
    assert track(run) < bound, f'tracking error after the swap {track(run):.3f} > {bound:.3f}'


def plant_alone(procs, extra=(), composed=False):
    """The plant in a process of its own, or composed with the fault injector in a container
    (the peer below then also takes the injector's outputs)."""
    common = ['--ros-args', '-p', f'scenario:={SMOKE}', '-p', 'min_subscribers:=1',
              '-p', 'stall_timeout:=30.0', *extra]
    if composed:
        return procs.start('plant', [node_exe('imftc_bringup', 'container'), '--nodes',
                                     'plant,fault_injector', *common,
                                     '-p', 'plant:wait_ready:=[fault_injector]'])
    return procs.start('plant', [node_exe('imftc_plant', 'plant_node'), *common])


class Peer:
    """An rclpy participant in the test's domain, acting as the plant's neighbours."""

    def __init__(self, domain: int, neighbours: bool = True):
        import rclpy
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('test_peer', context=self.ctx)
        from imftc_common.node_main import make_executor
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.states = []
        qos = C.qos_profile()
        dec = C.codec(C.MOTOR_STATE)
        self.node.create_subscription(C.msg_class(C.MOTOR_STATE.type_name), C.MOTOR_STATE.name,
                                      lambda d: self.states.append(dec.decode(d)), qos, raw=True)
        for t in (C.CLOCK, C.CURRENT_MEASURED, C.FAULT_TRUTH):   # (composed injector)
            self.node.create_subscription(C.msg_class(t.type_name), t.name, lambda d: None, qos,
                                          raw=True)
        if neighbours:   # the plant's inputs
            self.volt = self.publisher(C.VOLTAGE)
            self.load = self.publisher(C.LOAD_TORQUE)
        del make_executor

    def publisher(self, topic, node=None):
        return (node or self.node).create_publisher(C.msg_class(topic.type_name), topic.name,
                                                    C.qos_profile())

    def spin_until(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


@pytest.fixture
def peer(ros_env):
    t = Peer(int(ros_env['ROS_DOMAIN_ID']))
    yield t
    t.close()


@pytest.mark.parametrize('composed', [False, True])
def test_nan_and_wrong_size_inputs_are_refused_and_never_reach_the_plant(procs, peer, composed):
    from imftc_bringup.scenario import load
    from imftc_plant.stages import PlantStage
    p = plant_alone(procs, composed=composed)
    peer.spin_until(lambda: len(peer.states) >= 1 or not p.alive(), 60, 'state(0)')
    assert peer.states[0][0] == 0
    venc, lenc = C.codec(C.VOLTAGE), C.codec(C.LOAD_TORQUE)
    peer.volt.publish(venc.encode(0, (float('nan'), 1.0, 0.0)))         # NaN
    peer.volt.publish(venc.encode(0, (1.0, 2.0, 0.0))[:-8])             # wrong size
    peer.load.publish(lenc.encode(0, (float('inf'),)))                  # inf
    wait_until(lambda: p.text().count('refused message') >= 3, 30, 'three refusals logged')
    assert len(peer.states) == 1                  # nothing advanced the plant
    peer.volt.publish(venc.encode(0, (100.0, -50.0, 0.0)))
    peer.load.publish(lenc.encode(0, (0.5,)))
    peer.spin_until(lambda: len(peer.states) >= 2, 30, 'state(1)')
    stage = PlantStage(load(SMOKE))
    stage.advance(0, 100.0, -50.0, 0.5)
    assert peer.states[1] == (200_000, stage.state_values())   # exactly the valid inputs
    assert 'field u_alpha is nan' in p.text() and 'expected 44 bytes, got 36' in p.text()


@pytest.mark.parametrize('composed', [False, True])
def test_second_publisher_on_voltage_is_detected_and_refused(procs, peer, composed):
    p = plant_alone(procs, composed=composed)
    peer.spin_until(lambda: len(peer.states) >= 1, 60, 'state(0)')
    venc, lenc = C.codec(C.VOLTAGE), C.codec(C.LOAD_TORQUE)
    peer.volt.publish(venc.encode(0, (10.0, 0.0, 0.0)))
    peer.load.publish(lenc.encode(0, (0.0,)))
    peer.spin_until(lambda: len(peer.states) >= 2, 30, 'state(1)')
    intruder = peer.rclpy.create_node('intruder', context=peer.ctx)
    ipub = peer.publisher(C.VOLTAGE, intruder)
    wait_until(lambda: peer.node.count_publishers(C.VOLTAGE.name) >= 2, 30, 'the intruder')
    ipub.publish(venc.encode(200_000, (300.0, 300.0, 0.0)))
    assert p.wait(timeout=30) == 1
    assert 'second publisher on /control/voltage' in p.text()
    peer.ex.spin_once(timeout_sec=0.2)
    assert len(peer.states) == 2                  # the intruder's step never ran
    intruder.destroy_node()


@pytest.mark.parametrize('args, message', [
    (['--observer', 'xyz'], "unknown observer 'xyz'"),
    (['--observer', 'lo', '--scenario', '/nonexistent.yaml'], 'scenario file not found'),
    (['--observer', 'lo', '--placement', 'plant+lidar'], "unknown node 'lidar'"),
    (['--observer', 'lo', '--placement', 'plant+ev,ev'], "node 'ev' is in two groups"),
    (['--observer', 'lo', '--realtime', 'fast'], "--realtime needs a number >= 0, got 'fast'"),
    (['--observer', 'lo', '--wrap', 'gps=ip netns exec a'], "--wrap 'gps=ip netns exec a'"),
    (['--observer', 'lo', '--placement', 'all', '--wrap', 'plant=ip netns exec a',
      '--wrap', 'ev=ip netns exec b'], 'cannot have different wraps'),
])
def test_run_graph_rejects_bad_arguments(procs, tmp_path, args, message):
    base = ['--scenario', str(SMOKE), '--out', str(tmp_path / 'x.mcap')]
    r = subprocess.run(['bash', script('run_graph.sh')] + base + args, env=procs.env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / 'x.logs').exists()     # nothing was started


def test_node_with_bad_parameter_exits_with_one_line_naming_it(procs, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    stall_timeout: "soon"\n')
    r = subprocess.run([node_exe('imftc_plant', 'plant_node'), '--ros-args', '--params-file',
                        str(bad), '-p', f'scenario:={SMOKE}'], env=procs.env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert 'stall_timeout' in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = subprocess.run([node_exe('imftc_observers', 'observer_node'), '--ros-args',
                        '-p', f'scenario:={SMOKE}', '-p', 'observer:=ukf'], env=procs.env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown observer 'ukf'" in r.stderr
    # composed: the node with the bad parameter is named, the process exits 2
    r = subprocess.run([node_exe('imftc_bringup', 'container'), '--nodes', 'plant,observer_lo',
                        '--ros-args', '-p', f'scenario:={SMOKE}', '-p', 'observer_lo:observer:=ukf'],
                       env=procs.env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    from imftc_observers.registry import expected
    assert r.stderr.strip() == ("observer_lo: parameter observer: unknown observer 'ukf' "
                                f"(expected {expected()})"), r.stderr
    r = subprocess.run([node_exe('imftc_bringup', 'container'), '--nodes', 'plant,lidar',
                        '--ros-args'], env=procs.env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'lidar' in r.stderr
