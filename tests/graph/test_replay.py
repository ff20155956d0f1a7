"""Replay, re-observation and the report on graph bags (issue: replay, swap, comparison)."""
from __future__ import annotations

import subprocess
import time

import pytest

from conftest import SMOKE, script

from imftc_common import contract as C
from imftc_common.bag import BagReader


@pytest.fixture
def graph_bag(procs, tmp_path):
    """A smoke run through the graph with the EKF."""
    bag = tmp_path / 'graph.mcap'
    g = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                  '--observer', 'ekf', '--out', bag, '--quiet'])
    assert g.wait(timeout=300) == 0, g.text()
    return bag


def test_reobserve_with_the_recording_observer_gives_the_bag_back(procs, tmp_path, graph_bag):
    same = tmp_path / 're_ekf.mcap'
    r = subprocess.run(['bash', script('reobserve.sh'), str(graph_bag), '--observer', 'ekf',
                        '--out', str(same)], env=procs.env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert same.read_bytes() == graph_bag.read_bytes()       # bitwise
    other = tmp_path / 're_lo.mcap'
    r = subprocess.run(['bash', script('reobserve.sh'), str(graph_bag), '--observer', 'lo',
                        '--out', str(other)], env=procs.env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    a, b = BagReader(graph_bag), BagReader(other)
    assert a.counts() == b.counts()
    for t in C.ALL_TOPICS:           # only the estimate differs, and it names the LO
        same_topic = [m[3] for m in a.messages([t.name])] == [m[3] for m in b.messages([t.name])]
        assert same_topic == (t is not C.ESTIMATE), t.name
    dec = C.codec(C.ESTIMATE)
    assert {dec.decode(m[3])[2] for m in b.messages([C.ESTIMATE.name])} == {'lo'}


class Listener:
    """Counts /clock and /motor/state messages in the test's domain."""

    def __init__(self, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('listener', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.got = {C.CLOCK.name: [], C.MOTOR_STATE.name: []}
        for t in (C.CLOCK, C.MOTOR_STATE):
            self.node.create_subscription(
                C.msg_class(t.type_name), t.name,
                lambda d, n=t.name: self.got[n].append((time.monotonic(), bytes(d))),
                C.qos_profile(), raw=True)

    def spin_until_counts(self, want, timeout):
        """Take messages until every topic has `want[topic]` of them (bounded)."""
        deadline = time.monotonic() + timeout
        while any(len(self.got[t]) < n for t, n in want.items()):
            if time.monotonic() > deadline:
                break
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def test_replay_paced_republishes_the_recorded_payloads_in_order(procs, graph_bag):
    lst = Listener(int(procs.env['ROS_DOMAIN_ID']))
    try:
        rate = 4.0
        p = procs.start('replay', ['bash', script('replay.sh'), str(graph_bag), '--rate',
                                   str(rate), '--topics', '/clock', '/motor/state'])
        recorded = {t: [m[3] for m in BagReader(graph_bag).messages([t])] for t in lst.got}
        lst.spin_until_counts({t: len(v) for t, v in recorded.items()}, 120)
        assert p.wait(timeout=30) == 0, p.text()
    finally:
        lst.close()
    for topic, got in lst.got.items():
        assert [d for _, d in got] == recorded[topic], topic      # every payload, in order
    # paced by the recorded clock: 1 s of recording at x4 may not be sent in less than 0.25 s
    # (an upper bound would measure the machine's load, not the replayer)
    import re
    elapsed = float(re.search(r'replay: \d+ messages on 2 topics from .* in ([0-9.]+) s',
                              p.text()).group(1))
    assert elapsed >= 0.9 * (1.0 / rate)


def test_replay_missing_bag_and_unknown_topic_are_one_line_errors(procs, tmp_path, graph_bag):
    r = subprocess.run(['bash', script('replay.sh'), str(tmp_path / 'nope.mcap')],
                       env=procs.env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'nope.mcap' in r.stderr
    r = subprocess.run(['bash', script('replay.sh'), str(graph_bag), '--topics', '/nope'],
                       env=procs.env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and '/nope' in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_report_reads_graph_bags(procs, tmp_path, graph_bag):
    out = tmp_path / 'report'
    r = subprocess.run(['bash', script('report.sh'), str(graph_bag), '--out', str(out),
                        '--quiet'], env=procs.env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    text = (out / 'report.md').read_text()
    assert 'ekf' in text
    for fig in ('fig_speed.png', 'fig_flux.png', 'fig_currents.png', 'fig_ev.png', 'fig_ftc.png'):
        assert (out / fig).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
