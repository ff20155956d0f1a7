"""The graph spread over two hosts: network namespaces joined by a veth pair (needs root + ip).

Discovery goes over the veth (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET inside the namespaces); the
lockstep does not care where a node runs, so the bag must still equal the simulator's.
"""
from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from conftest import SMOKE, script
from test_graph import run_sim

from imftc_common import contract as C


def sh(*args):
    subprocess.run(args, check=True, capture_output=True, timeout=30)


@pytest.fixture
def two_hosts():
    if os.geteuid() != 0 or shutil.which('ip') is None:
        pytest.skip('needs root and iproute2 to create network namespaces')
    tag = f'{os.getpid() % 100000}'
    a, b = f'imftcA{tag}', f'imftcB{tag}'
    va, vb = f'ia{tag}', f'ib{tag}'
    net = f'10.{200 + os.getpid() % 50}.{os.getpid() % 250}'
    try:
        sh('ip', 'netns', 'add', a)
        sh('ip', 'netns', 'add', b)
        sh('ip', 'link', 'add', va, 'type', 'veth', 'peer', 'name', vb)
        sh('ip', 'link', 'set', va, 'netns', a)
        sh('ip', 'link', 'set', vb, 'netns', b)
        for ns, dev, host in ((a, va, 1), (b, vb, 2)):
            sh('ip', '-n', ns, 'addr', 'add', f'{net}.{host}/24', 'dev', dev)
            sh('ip', '-n', ns, 'link', 'set', dev, 'up')
            sh('ip', '-n', ns, 'link', 'set', 'lo', 'up')
            sh('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)   # DDS discovery
        yield a, b
    finally:
        for ns in (a, b):
            subprocess.run(['ip', 'netns', 'delete', ns], capture_output=True, timeout=30)


def test_graph_across_two_network_namespaces_equals_simulator(procs, tmp_path, two_hosts):
    a, b = two_hosts
    bag = tmp_path / 'multihost.mcap'
    env = dict(procs.env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    on_a = ['plant', 'fault_injector', 'recorder']
    on_b = ['ev', 'controller', *(f'observer_{o}' for o in C.OBSERVER_NAMES)]
    wraps = [f'--wrap={n}=ip netns exec {a}' for n in on_a] + \
            [f'--wrap={n}=ip netns exec {b}' for n in on_b]
    # one component container per host
    args = ['bash', script('run_graph.sh'), '--scenario', SMOKE, '--observer', 'ekf',
            '--out', bag, '--quiet', '--placement', '+'.join(on_a) + ',' + '+'.join(on_b)]
    for w in wraps:
        args += ['--wrap', w.split('=', 1)[1]]
    g = procs.start('run_graph', args, env=env)
    assert g.wait(timeout=300) == 0, g.text()
    assert bag.read_bytes() == run_sim(tmp_path).read_bytes()
