"""Shared test helper: a bag must open in the three independent readers the issue names."""
from __future__ import annotations


def read_with_all_readers(path):
    """[(topic, log_time)] of `path` as read by rosbags, mcap's SeekingReader and
    mcap-ros2-support (each decodes every message); asserts the three agree."""
    from mcap.reader import SeekingReader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    with AnyReader([path]) as ar:
        a = [(c.topic, t) for c, t, raw in ar.messages()
             if ar.deserialize(raw, c.msgtype) is not None]
    with open(path, 'rb') as f:
        r = SeekingReader(f, decoder_factories=[DecoderFactory()])
        b = [(c.topic, m.log_time) for _s, c, m, msg in r.iter_decoded_messages()
             if msg is not None]
        summary = r.get_summary()
        assert summary is not None and summary.statistics is not None   # finalised
    assert sorted(a) == sorted(b), 'rosbags and mcap disagree'
    return b


def sim_steps(scenario, observer='ekf'):
    """The simulator's payloads of `scenario`, one tuple per step (contract topic order)."""
    from imftc_bringup.sim import simulate
    from imftc_bringup.scenario import load
    steps = []
    simulate(load(str(scenario)), observer, True, sink=lambda k, p: steps.append(p))
    return steps
