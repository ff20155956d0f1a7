"""The bridge's ROS-free core (issue 12): decimation, channel descriptions, a server that never
waits for its clients. A real WebSocket client (the `websockets` package) talks to it."""
from __future__ import annotations

import asyncio
import socket
import threading

import pytest

from imftc_bringup import foxglove_bridge as F
from imftc_bringup.foxglove_client import Client
from imftc_common import contract as C
from imftc_common.bag import message_definition


def test_decimation_is_by_simulation_time():
    assert F.decimation(2e-4, 50.0) == 100          # every 20 ms of simulation
    assert F.decimation(1e-4, 50.0) == 200
    assert F.decimation(2e-4, 1e6) == 1             # never less than every step
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(F.BridgeConfigError, match='rate_hz'):
            F.decimation(2e-4, bad)
    d = F.Decimator(200_000, 100)
    kept = [k for k in range(1001) if d.keep(k * 200_000)]
    assert kept == list(range(0, 1001, 100))
    assert not d.keep(100)                          # off the step grid: never


def test_port_validation():
    assert F.check_port(0) == 0 and F.check_port(65535) == 65535
    for bad in (-1, 65536, 8765.0, '8765', True):
        with pytest.raises(F.BridgeConfigError, match='port: must be an integer 0..65535'):
            F.check_port(bad)


def test_channel_specs_carry_the_bag_schemas():
    specs = F.channel_specs()
    assert [s.topic for s in specs] == [t.name for t in C.ALL_TOPICS]
    for s, t in zip(specs, C.ALL_TOPICS):
        assert s.schema_name == t.type_name
        assert s.schema_text == message_definition(t.type_name)   # one definition, reused


def _server(**kw):
    specs = [s for s in F.channel_specs() if s.topic in (C.MOTOR_STATE.name, C.CLOCK.name)]
    return F.LiveServer(specs, 200_000, 10, port=0,
                        parameters=F.scenario_parameters('t', 'a: 1\n', 2e-4, 10), **kw)


def test_server_forwards_kept_steps_to_subscribers_only():
    srv = _server()
    enc = C.codec(C.MOTOR_STATE)
    try:
        async def run():
            async with Client(srv.port) as c:
                await c.subscribe([C.MOTOR_STATE.name])
                await c.until(lambda: srv.subscribed(C.MOTOR_STATE.name), 10, 'subscription')
                assert not srv.subscribed(C.CLOCK.name)
                sent = []
                for k in range(100):
                    data = enc.encode(k * 200_000, [float(k)] * 9)
                    if srv.forward(C.MOTOR_STATE.name, k * 200_000, data):
                        sent.append(data)
                    assert not srv.forward(C.CLOCK.name, k * 200_000, b'x')   # nobody watches
                await c.until(lambda: len(c.messages) == 10, 10, '10 messages')
                params = await c.get_parameters(['imftc/scenario_yaml', 'imftc/decimation_steps'])
                return c, sent, params
        c, sent, params = asyncio.run(run())
    finally:
        srv.stop()
    assert [d for _t, _l, d in c.messages] == sent          # steps 0, 10, ..., 90, unchanged
    assert [lt for _t, lt, _d in c.messages] == [k * 200_000 for k in range(0, 100, 10)]
    assert c.times == [k * 200_000 for k in range(0, 100, 10)]
    assert params == {'imftc/scenario_yaml': 'a: 1\n', 'imftc/decimation_steps': 10}
    ch = c.channels[C.MOTOR_STATE.name]
    assert (ch['encoding'], ch['schemaEncoding']) == ('cdr', 'ros2msg')
    assert ch['metadata']['fields'] == ','.join(C.MOTOR_STATE.fields)


def test_a_client_that_stops_reading_never_blocks_the_server():
    """forward() of ~60 MB to a subscribed client that reads nothing returns (the SDK drops the
    oldest messages of a full per-client queue); the client then gets a fraction of them."""
    srv = _server()
    try:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect(('127.0.0.1', srv.port))
        s.setblocking(False)
        payload = C.CDR_HEADER + bytes(20_000)
        n = 3000

        async def run():
            async with Client(srv.port, sock=s) as c:
                await c.subscribe([C.MOTOR_STATE.name])
                await c.until(lambda: srv.subscribed(C.MOTOR_STATE.name), 10, 'subscription')
                done = threading.Event()

                def push():
                    for k in range(n):
                        srv.forward(C.MOTOR_STATE.name, k * 10 * 200_000, payload)
                    done.set()
                t = threading.Thread(target=push, daemon=True)
                t.start()
                # the client does not read while the server is pushed; a bounded wait
                assert await asyncio.to_thread(done.wait, 120), 'forward() blocked'
                while await c.receive(1.0):
                    pass
                return c
        c = asyncio.run(run())
    finally:
        srv.stop()
    assert srv.forwarded[C.MOTOR_STATE.name] == n
    assert 0 < len(c.messages) < n                # dropped for the slow client, not waited for


def _resolve(msg, path: str):
    """Evaluate a Foxglove message path such as 'position[4]' or 'wrench.torque.z'."""
    import re
    for part in path.split('.'):
        m = re.fullmatch(r'(\w+)(?:\[(\d+)\])?', part)
        msg = getattr(msg, m.group(1))
        if m.group(2) is not None:
            msg = msg[int(m.group(2))]
    return msg


def test_shipped_layout_is_generated_and_every_path_names_its_value():
    """The layout's paths, applied to real messages (decoded by rosbags), give the contract
    value they are labelled with: the layout cannot plot the wrong field."""
    import json
    from rosbags.typesys import Stores, get_typestore
    from imftc_bringup import foxglove_layout as L
    assert L.DEFAULT_OUT.read_text() == L.text()          # regenerate after a contract change
    ts = get_typestore(Stores.ROS2_JAZZY)
    cfg = json.loads(L.DEFAULT_OUT.read_text())['configById']
    checked = 0
    for pid, panel in cfg.items():
        for s in panel.get('paths', []):
            topic_name, _, rest = s['value'].partition('.')
            topic = C.BY_NAME['/' + topic_name.lstrip('/')]
            values = [float(i + 1) for i in range(len(topic.fields))]   # value i = i + 1
            enc = C.codec(topic)
            enc = enc.encoder('ekf') if hasattr(enc, 'encoder') else enc
            msg = ts.deserialize_cdr(enc.encode(1_000_000, values), topic.type_name)
            got = _resolve(msg, rest)
            if pid.startswith('Plot!'):
                field = s['label'].split(' ')[0]
                assert got == values[topic.fields.index(field)], (pid, s)
            else:
                assert got == 'ekf', (pid, s)                  # the observer's name
            checked += 1
    assert checked >= 20
    layout_ids = json.dumps(json.loads(L.DEFAULT_OUT.read_text())['layout'])
    assert all(f'"{pid}"' in layout_ids for pid in cfg)      # every panel is placed
