"""Live view (issue 12): real Foxglove WebSocket clients against the bridge on a smoke graph.

The bridge serves the running graph; the clients speak the protocol with the `websockets`
package, exactly as the Foxglove app does (subprotocol offered: foxglove.sdk.v1 and its old name
foxglove.websocket.v1). What they receive is decoded by an independent reader (rosbags) and
compared with the bag the graph recorded (read with mcap-ros2-support): same bytes, same
values, at the decimated steps.
"""
from __future__ import annotations

import asyncio
import re
import socket

import pytest

from conftest import SMOKE, node_exe, script, wait_until

from imftc_bringup.foxglove_client import Client
from imftc_common import contract as C
from imftc_bringup.scenario import load


SCN = load(SMOKE)
TS_NS = SCN.run.Ts_ns
N = SCN.run.n_steps
EVERY = 100                 # default 50 Hz of simulation time at Ts = 200 us
WATCHED = (C.MOTOR_STATE.name, C.ESTIMATE.name)


def start_bridge(procs, name, *params):
    """A bridge on a free port (port 0: the system picks); returns (proc, port)."""
    p = procs.start(name, [node_exe('imftc_bringup', 'foxglove_bridge'), '--ros-args',
                           '-r', f'__node:={name}', '-p', f'scenario:={SMOKE}', '-p', 'port:=0',
                           *params])
    m = wait_until(lambda: re.search(r'serving ws://127\.0\.0\.1:(\d+)', p.text()) or
                   (not p.alive() and pytest.fail(p.text())), 60, f'{name} serving')
    return p, int(m.group(1))


def slow_socket(port):
    """A connected socket with the smallest receive buffer: a client that does not read
    pushes back on the server after a few kB instead of the default ~100 kB-6 MB."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(('127.0.0.1', port))
    s.setblocking(False)
    return s


def bag_messages(path):
    """{(topic, stamp): (cdr bytes, decoded message)} of the recorded bag (mcap-ros2-support)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = {}
    with open(path, 'rb') as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in r.iter_decoded_messages():
            out[(channel.topic, message.log_time)] = (message.data, decoded)
        schemas = {s.name: s.data.decode() for s in r.get_summary().schemas.values()}
    return out, schemas


def check_against_bag(client, bag, typestore):
    """Every message the client received is the bag's, byte for byte and value for value."""
    for topic, log_time, data in client.messages:
        stamp = C.stamp_of(data)
        assert log_time == stamp, topic                  # log time = simulation time
        assert stamp % (EVERY * TS_NS) == 0, (topic, stamp)   # decimated by step
        raw, ref = bag[(topic, stamp)]
        assert data == raw, (topic, stamp)               # the bytes on the wire, unchanged
        got = typestore.deserialize_cdr(data, C.BY_NAME[topic].type_name)
        assert list(got.name) == list(C.BY_NAME[topic].fields)
        assert list(got.position) == list(ref.position), (topic, stamp)
        assert got.header.frame_id == ref.header.frame_id
    stamps = {}
    for topic, _t, data in client.messages:
        stamps.setdefault(topic, []).append(C.stamp_of(data))
    for topic, s in stamps.items():
        assert s == sorted(set(s)), f'{topic}: out of order or duplicated'
    return stamps


def test_clients_see_the_recorded_values_and_a_stalled_client_does_not_stall_the_graph(
        procs, tmp_path):
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    bridge, port = start_bridge(procs, 'foxglove_bridge')
    # a second bridge forwarding every step, for the client that stops reading: ~8 MB for the
    # smoke run, more than socket buffers and the SDK's 1024-message backlog can hold
    every, every_port = start_bridge(procs, 'foxglove_bridge_all', '-p', 'rate_hz:=5000.0')
    bag = tmp_path / 'run.mcap'
    # slowed (10 s for the 1 s run) so that a client can join mid-run; pacing is the plant's.
    # --foxglove: the recorder serves the run too (no second delivery of any message)
    graph = procs.start('run_graph', ['bash', script('run_graph.sh'), '--scenario', SMOKE,
                                      '--observer', 'ekf', '--out', bag, '--quiet',
                                      '--realtime', '0.1', '--foxglove', '0'])
    tap_port = int(wait_until(lambda: re.search(r'live view in Foxglove: ws://127\.0\.0\.1:(\d+)',
                                                graph.text()) or
                              (not graph.alive() and pytest.fail(graph.text())),
                              120, 'the run\'s live-view address').group(1))

    async def watch():
        first = Client(port)
        tap = Client(tap_port)
        stalled = Client(every_port, sock=slow_socket(every_port))
        async with first, tap, stalled:
            await stalled.subscribe([t.name for t in C.ALL_TOPICS], timeout=60)
            await first.subscribe(WATCHED, timeout=60)
            await tap.subscribe(WATCHED, timeout=60)
            assert first.server_info['supportedEncodings'] == ['cdr']
            # join mid-run: once the first client has seen 0.2 s of simulation
            await first.until(lambda: any(t >= 0.2e9 for _, t, _d in first.messages), 120,
                              'message at t >= 0.2 s')
            joined_at = max(t for _, t, _d in first.messages)
            async with Client(port) as second:
                await second.subscribe(WATCHED)
                params = await second.get_parameters(['imftc/scenario_yaml',
                                                      'imftc/decimation_steps', 'imftc/Ts'])

                async def read(c):
                    while graph.alive():
                        await c.receive(0.1)
                    while await c.receive(1.0):   # what is still queued after the run
                        pass
                await asyncio.gather(read(first), read(second), read(tap))
            assert graph.wait(timeout=300) == 0, graph.text()   # the stalled client held nothing
            while await stalled.receive(1.0):   # only now does it read
                pass
        return first, second, tap, stalled, params, joined_at

    try:
        first, second, tap, stalled, params, joined_at = asyncio.run(
            asyncio.wait_for(watch(), timeout=600))
    except AssertionError as e:   # say what the processes said
        raise AssertionError(f'{e}\n--- bridge:\n{bridge.text()}\n--- bridge (all steps):\n'
                             f'{every.text()}\n--- run_graph:\n{graph.text()}') from None
    bagged, schemas = bag_messages(bag)

    # advertisements: every contract topic, ros2msg schema = the bag's schema text, cdr
    for t in C.ALL_TOPICS:
        ch = first.channels[t.name]
        assert (ch['encoding'], ch['schemaEncoding'], ch['schemaName']) == \
            ('cdr', 'ros2msg', t.type_name)
        assert ch['schema'] == schemas[t.type_name]
    assert params['imftc/scenario_yaml'] == SMOKE.read_text()
    assert params['imftc/decimation_steps'] == EVERY and params['imftc/Ts'] == SCN.run.Ts

    a = check_against_bag(first, bagged, ts)
    b = check_against_bag(second, bagged, ts)
    r = check_against_bag(tap, bagged, ts)
    assert set(a) == set(WATCHED) == set(b) == set(r)
    assert tap.channels.keys() == first.channels.keys()
    # the recorder's server: no discovery in between, it sees what the recorder records
    for topic in WATCHED:
        assert len(r[topic]) >= 0.6 * (N // EVERY + 1) and r[topic][-1] == N * TS_NS, topic
    # The first client sees the run from its first seconds to its end (51 decimated steps): the
    # bridge's readers are created after the graph's barrier and need discovery, which took up
    # to 2.4 s wall on the loaded 2-core machine (first sample at t = 0.48 s in a 0.2x run), i.e.
    # 0.24 s of this 0.1x run: >= 50 % of the steps.
    for topic in WATCHED:
        assert len(a[topic]) >= 0.5 * (N // EVERY + 1), (topic, len(a[topic]))
        assert a[topic][-1] == N * TS_NS, topic      # ... up to the last step
        # the late client got what came after it joined, to the end as well
        assert min(b[topic]) >= joined_at and b[topic][-1] == N * TS_NS, topic
        assert len(b[topic]) >= 0.5 * (N * TS_NS - joined_at) / (EVERY * TS_NS), topic
    assert first.times and first.times == sorted(first.times)   # server clock = sim time
    assert max(first.times) == N * TS_NS

    # The stalled client: its backlog overflowed (the server dropped the oldest messages
    # instead of waiting), so it holds far fewer than the 5001 steps the bridge forwarded.
    got = [C.stamp_of(d) for tp, _t, d in stalled.messages if tp == C.MOTOR_STATE.name]
    assert 0 < len(got) < (N + 1) // 2, len(got)
    # serving the run changed nothing in its recording: the bag is the simulator's, bit for bit
    sim = tmp_path / 'sim.mcap'
    assert procs.start('sim', ['bash', script('sim.sh'), '--scenario', SMOKE, '--observer',
                               'ekf', '--out', sim]).wait(timeout=300) == 0
    assert sim.read_bytes() == bag.read_bytes()
    every.stop()
    forwarded = re.search(r'forwarded .*?/motor/state (\d+)', every.log.read_text())
    assert forwarded and int(forwarded.group(1)) > 2 * len(got), every.log.read_text()


@pytest.mark.parametrize('port, why', [('70000', 'port: must be an integer 0..65535'),
                                       ('-1', 'port: must be an integer 0..65535'),
                                       ('in_use', 'Address already in use')])
def test_bad_or_busy_port_is_a_one_line_error_exit_2(procs, port, why):
    held = None
    if port == 'in_use':
        held = socket.socket()
        held.bind(('127.0.0.1', 0))
        held.listen(1)
        port = str(held.getsockname()[1])
    try:
        p = procs.start('bridge', [node_exe('imftc_bringup', 'foxglove_bridge'), '--ros-args',
                                   '-p', f'scenario:={SMOKE}', '-p', f'port:={port}'])
        assert p.wait(timeout=60) == 2
        lines = [ln for ln in p.text().splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith('foxglove_bridge: ') and why in lines[0], \
            lines
    finally:
        if held is not None:
            held.close()


def one_line_exit_2(p, why):
    assert p.wait(timeout=120) == 2
    lines = [ln for ln in p.text().splitlines() if ln.strip() and not ln.startswith('WARNING:')]
    assert len(lines) == 1 and why in lines[0], lines


def test_run_graph_and_replay_refuse_a_busy_port_or_a_missing_bag_before_starting(procs,
                                                                                 tmp_path):
    held = socket.socket()
    held.bind(('127.0.0.1', 0))
    held.listen(1)
    busy = str(held.getsockname()[1])
    try:
        out = tmp_path / 'never.mcap'
        one_line_exit_2(procs.start('run_graph', [
            'bash', script('run_graph.sh'), '--scenario', SMOKE, '--observer', 'lo', '--out',
            out, '--foxglove', busy]), f'run_graph: --foxglove: cannot serve on 127.0.0.1:{busy}')
        assert not out.exists() and not out.with_suffix('.logs').exists()   # nothing started
        one_line_exit_2(procs.start('run_graph_bad', [
            'bash', script('run_graph.sh'), '--scenario', SMOKE, '--observer', 'lo', '--out',
            out, '--foxglove', 'http']), 'run_graph: --foxglove: port must be an integer')
        one_line_exit_2(procs.start('replay', [
            'bash', script('replay.sh'), tmp_path / 'missing.mcap', '--foxglove']),
            'missing.mcap: no such file')
    finally:
        held.close()
