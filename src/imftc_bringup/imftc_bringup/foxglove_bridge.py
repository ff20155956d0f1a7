"""Live view of a run in Foxglove: the ROS-free core of the ``foxglove_bridge`` node.

Not in the paper: viewing infrastructure (issue 12). A ``LiveServer`` serves the contract topics
over the Foxglove WebSocket protocol (``foxglove-sdk``): one channel per topic, schema encoding
``ros2msg`` with the same definition text the bags carry (``bag.message_definition``), message
encoding ``cdr``, and the payloads forwarded are the very bytes published on the wire. A viewer
cannot follow the lockstep's thousands of steps per second, so each topic is decimated by
simulation step (``Decimator``: steps k with k % M == 0, M from the wanted rate in Hz of
simulation time, default 50 Hz, i.e. every 100th step at Ts = 200 us). The run's scenario text
(the one the bags store, ``steps.scenario_metadata``) is served as server parameters.

The server never waits for a client: ``foxglove-sdk`` queues at most ``message_backlog_size``
messages per client and drops the oldest one when that queue is full (a client that stops
reading loses data, the graph does not slow down).

The server's WebSocket subprotocol is ``foxglove.sdk.v1`` (the SDK's name for the protocol
formerly called ``foxglove.websocket.v1``; the messages are the same). Current Foxglove apps
offer it; a client must offer it too.
"""
from __future__ import annotations

from dataclasses import dataclass

from imftc_common import contract as C

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 50.0
SUBPROTOCOL = 'foxglove.sdk.v1'
LEGACY_SUBPROTOCOL = 'foxglove.websocket.v1'


class BridgeConfigError(ValueError):
    """A bad bridge setting (port, rate, topic): the message names it. Exit code 2."""


def check_port(port) -> int:
    """A TCP port number 0..65535 (0: the system picks a free one). Not in the paper."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise BridgeConfigError(f'port: must be an integer 0..65535, got {port!r}')
    return port


def decimation(Ts: float, rate_hz: float) -> int:
    """Steps per forwarded sample: M = round(1 / (rate_hz * Ts)), at least 1 (every step).

    Not in the paper. rate_hz is in Hz of simulation time (a 20 s run at 50 Hz gives ~1000
    samples per topic whatever the wall-clock speed of the graph)."""
    if not (isinstance(rate_hz, (int, float)) and rate_hz > 0 and rate_hz == rate_hz):
        raise BridgeConfigError(f'rate_hz: must be > 0, got {rate_hz!r}')
    return max(1, round(1.0 / (rate_hz * Ts)))


class Decimator:
    """Keep the steps k = 0, M, 2M, ... of a run with sample period Ts_ns. Not in the paper."""

    def __init__(self, Ts_ns: int, every: int):
        if every < 1:
            raise BridgeConfigError(f'decimation: must be >= 1, got {every}')
        self.period_ns = Ts_ns * every

    def keep(self, stamp_ns: int) -> bool:
        return stamp_ns % self.period_ns == 0


@dataclass(frozen=True)
class ChannelSpec:
    """What a client is told about one topic (the Foxglove 'advertise' of a channel)."""
    topic: str
    schema_name: str          # 'sensor_msgs/msg/JointState'
    schema_text: str          # full ros2msg definition, as in the bags' Schema records
    fields: tuple             # the contract's value names (channel metadata, for people)
    doc: str


def channel_specs(topics=C.ALL_TOPICS):
    """One ChannelSpec per contract topic; needs AMENT_PREFIX_PATH (the .msg files)."""
    from imftc_common.bag import message_definition
    return [ChannelSpec(t.name, t.type_name, message_definition(t.type_name), t.fields, t.doc)
            for t in topics]


def scenario_parameters(name: str, yaml_text: str, Ts: float, every: int):
    """(name, value) pairs served as Foxglove parameters: the run's scenario and the rate."""
    return [('imftc/scenario_name', name), ('imftc/scenario_yaml', yaml_text),
            ('imftc/Ts', float(Ts)), ('imftc/decimation_steps', int(every)),
            ('imftc/sample_period', float(Ts * every))]


class LiveServer:
    """A Foxglove WebSocket server with one cdr channel per contract topic.

    ``forward(topic, stamp_ns, data)`` logs a payload if its step is kept by the decimator and a
    client is subscribed; it never blocks. The server's time (Foxglove's clock) follows the
    stamps forwarded, so the app's timeline is simulation time.
    """

    def __init__(self, specs, Ts_ns: int, every: int, *, host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT, parameters=(), name: str = 'imftc'):
        import foxglove
        from foxglove.websocket import Capability, ServerListener
        check_port(port)
        self.decimator = Decimator(Ts_ns, every)
        self._ctx = foxglove.Context()
        self.channels = {}
        for s in specs:
            self.channels[s.topic] = foxglove.Channel(
                s.topic, schema=foxglove.Schema(name=s.schema_name, encoding='ros2msg',
                                                data=s.schema_text.encode('utf-8')),
                message_encoding='cdr', context=self._ctx,
                metadata={'fields': ','.join(s.fields), 'doc': s.doc})
        params = [foxglove.Parameter(n, value=v) for n, v in parameters]

        class Listener(ServerListener):
            def on_get_parameters(self, client, names, request_id=None):
                return [p for p in params if not names or p.name in names]

            def on_set_parameters(self, client, parameters, request_id=None):
                return params            # read-only: the run's settings cannot change

        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self._ctx,
                capabilities=[Capability.Time, Capability.Parameters],
                server_listener=Listener(), supported_encodings=['cdr'])
        except (RuntimeError, OverflowError, ValueError) as e:
            raise BridgeConfigError(f'cannot serve on {host}:{port}: '
                                    f'{str(e).splitlines()[0]}') from None
        self.port = self.server.port
        self.forwarded = {t: 0 for t in self.channels}
        self.last_time = -1

    def subscribed(self, topic: str) -> bool:
        """True while at least one client is subscribed to the topic's channel."""
        return self.channels[topic].has_sinks()

    def forward(self, topic: str, stamp_ns: int, data: bytes) -> bool:
        """Log `data` on the topic's channel if its step is kept; True if it was sent."""
        if not self.decimator.keep(stamp_ns):
            return False
        ch = self.channels[topic]
        if not ch.has_sinks():
            return False
        ch.log(bytes(data), log_time=stamp_ns)
        self.forwarded[topic] += 1
        if stamp_ns > self.last_time:
            self.last_time = stamp_ns
            self.server.broadcast_time(stamp_ns)
        return True

    def stop(self) -> None:
        self.server.stop()


def serve_run(scn, topics=C.ALL_TOPICS, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
              rate_hz: float = DEFAULT_RATE_HZ) -> LiveServer:
    """The live server of one run (graph, replay): its topics, decimation and scenario text."""
    from imftc_common.steps import scenario_metadata
    every = decimation(scn.run.Ts, rate_hz)
    meta = scenario_metadata(scn)
    return LiveServer(channel_specs(topics), scn.run.Ts_ns, every, host=host, port=port,
                      parameters=scenario_parameters(meta['name'], meta['yaml'], scn.run.Ts,
                                                     every),
                      name=f'imftc {meta["name"]}')


def serving_line(who: str, server: LiveServer, host: str, n_topics: int, Ts: float) -> str:
    """The line a tool prints when it serves (a launcher and the tests read the port from it)."""
    every = round(server.decimator.period_ns / (Ts * 1e9))
    return (f'{who}: serving ws://{host}:{server.port} ({n_topics} channels, every {every} '
            f'steps = {1.0 / (every * Ts):g} Hz of simulation time)')


def check_port_free(host: str, port: int) -> None:
    """BridgeConfigError if `port` cannot be bound on `host` now (a launcher's check before it
    starts anything; the server binds it again later, so this is a courtesy, not a lock)."""
    import socket
    check_port(port)
    if port == 0:
        return
    s = socket.socket(socket.AF_INET6 if ':' in host else socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
    except OSError as e:
        raise BridgeConfigError(f'cannot serve on {host}:{port}: {e.strerror}') from None
    finally:
        s.close()
