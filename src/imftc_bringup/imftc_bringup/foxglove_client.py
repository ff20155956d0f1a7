"""A minimal Foxglove WebSocket client (``websockets``): what the tests and the benchmark use to
watch a bridge the way the Foxglove app does. Not in the paper.

    python -m imftc_bringup.foxglove_client PORT [--topics T ...] [--idle S] [--max-time S]
                                                 [--wait S]

connects, waits for the advertisements, subscribes (default: every channel), reads until no
message came for ``--idle`` s (the run is over) and prints the message count per topic.

Protocol (the SDK's ``foxglove.sdk.v1``, formerly ``foxglove.websocket.v1``): JSON text frames
``serverInfo``, ``advertise`` (channels: id, topic, encoding, schemaName, schemaEncoding,
schema), ``parameterValues``; binary frames opcode 0x01 = message data
(u32 subscription id, u64 log time ns, payload) and 0x02 = server time (u64 ns).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import struct
import sys
import time

from imftc_bringup.foxglove_bridge import LEGACY_SUBPROTOCOL, SUBPROTOCOL

_MSG = struct.Struct('<IQ')
_TIME = struct.Struct('<Q')


class Client:
    """One connection. Use ``async with Client(port) as c``; every wait is bounded."""

    def __init__(self, port: int, host: str = '127.0.0.1', sock=None):
        self.url = f'ws://{host}:{port}'
        self.sock = sock
        self.server_info = None
        self.channels = {}          # topic -> advertised channel (dict)
        self.by_sub = {}            # subscription id -> topic
        self.messages = []          # (topic, log_time_ns, payload bytes)
        self.times = []             # server time broadcasts (ns)
        self.parameters = {}
        self.ws = None

    async def __aenter__(self):
        import websockets
        self.ws = await websockets.connect(
            self.url, subprotocols=[SUBPROTOCOL, LEGACY_SUBPROTOCOL], max_size=None,
            sock=self.sock, open_timeout=10)
        return self

    async def connect_within(self, timeout: float):
        """Enter, retrying while the server is not listening yet (bounded by `timeout` s)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return await self.__aenter__()
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)   # the server's start-up is not ours to signal

    async def __aexit__(self, *exc):
        await self.ws.close()

    def _handle(self, frame) -> None:
        if isinstance(frame, (bytes, bytearray)):
            if frame[0] == 1:
                sub, t = _MSG.unpack_from(frame, 1)
                self.messages.append((self.by_sub[sub], t, bytes(frame[1 + _MSG.size:])))
            elif frame[0] == 2:
                self.times.append(_TIME.unpack_from(frame, 1)[0])
            return
        m = json.loads(frame)
        op = m.get('op')
        if op == 'serverInfo':
            self.server_info = m
        elif op == 'advertise':
            for c in m['channels']:
                self.channels[c['topic']] = c
        elif op == 'unadvertise':
            gone = set(m['channelIds'])
            self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}
        elif op == 'parameterValues':
            self.parameters.update({p['name']: p.get('value') for p in m['parameters']})

    async def receive(self, timeout: float):
        """Handle one frame: True; None if none came within `timeout` s; False once closed."""
        import websockets
        try:
            frame = await asyncio.wait_for(self.ws.recv(), timeout)
        except asyncio.TimeoutError:
            return None
        except websockets.ConnectionClosed:
            return False
        self._handle(frame)
        return True

    async def until(self, predicate, timeout: float, what: str):
        """Receive until `predicate()` holds (checked at least every 0.1 s); AssertionError
        naming `what` after `timeout` s or if the server closes the connection."""
        deadline = time.monotonic() + timeout
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0 or await self.receive(min(left, 0.1)) is False:
                raise AssertionError(f'foxglove client: no {what} within {timeout:.0f} s')

    async def subscribe(self, topics, timeout: float = 30.0) -> None:
        """Wait for the topics' advertisements, then subscribe to them."""
        await self.until(lambda: all(t in self.channels for t in topics), timeout,
                         f'advertisement of {", ".join(topics)}')
        subs = []
        for t in topics:
            sid = len(self.by_sub) + 1
            self.by_sub[sid] = t
            subs.append({'id': sid, 'channelId': self.channels[t]['id']})
        await self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    async def get_parameters(self, names, timeout: float = 10.0) -> dict:
        await self.ws.send(json.dumps({'op': 'getParameters', 'parameterNames': list(names),
                                       'id': 'imftc'}))
        await self.until(lambda: all(n in self.parameters for n in names), timeout,
                         f'parameters {", ".join(names)}')
        return {n: self.parameters[n] for n in names}

    async def read_until_idle(self, idle: float, max_time: float) -> None:
        deadline = time.monotonic() + max_time
        while time.monotonic() < deadline and await self.receive(idle):
            pass


async def _watch(port, topics, idle, max_time, wait):
    c = Client(port)
    await c.connect_within(wait)
    try:
        await c.until(lambda: c.channels, 30.0, 'advertisement')
        await c.subscribe(topics or sorted(c.channels))
        await c.read_until_idle(idle, max_time)
    finally:
        await c.ws.close()
    counts = {}
    for topic, _t, _d in c.messages:
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='foxglove_client', description=__doc__.splitlines()[0])
    ap.add_argument('port', type=int)
    ap.add_argument('--topics', nargs='+', default=None)
    ap.add_argument('--idle', type=float, default=5.0, help='s without a message: done')
    ap.add_argument('--max-time', type=float, default=3600.0)
    ap.add_argument('--wait', type=float, default=0.0,
                    help='s to retry connecting while the server is not up yet')
    a = ap.parse_args(argv)
    try:
        counts = asyncio.run(_watch(a.port, a.topics, a.idle, a.max_time, a.wait))
    except (OSError, AssertionError) as e:
        print(f'foxglove_client: {e}', file=sys.stderr)
        return 1
    total = sum(counts.values())
    print(f'foxglove_client: {total} messages: '
          + ', '.join(f'{t} {n}' for t, n in sorted(counts.items())), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
