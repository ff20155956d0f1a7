"""Bag I/O speed: the project's BagWriter/BagReader against the mcap library's Writer/reader.

Not in the paper. Why bag.py keeps a writer and a reader of its own (issue 11, measured in one
run, variants interleaved): the payloads of ``--steps`` simulator steps (10 contract topics per
step, 200,000 messages by default, smoke scenario repeated) are

    own writer:   imftc_common.bag.BagWriter (zstd level 3, 768 KiB chunks, message indexes)
    mcap writer:  mcap.writer.Writer, same chunk size, zstd, the same schemas and channels
    own reader:   BagReader(path).messages()                  (log-time order)
    mcap reader:  mcap.reader.make_reader(f).iter_messages(log_time_order=True) (SeekingReader)

each on the same input (the readers on the own writer's file), best and median of ``--repeat``.

    scripts/bench_bag.sh [--steps N] [--repeat R]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

SCENARIO = os.path.join('ros_ws', 'scenarios', 'smoke.yaml')


def _payloads(n_steps: int):
    """[(topic, type_name, stamp_ns, cdr)] of n_steps steps in canonical order."""
    from imftc_bringup.sim import simulate
    from imftc_common import contract as C
    from imftc_bringup.scenario import load
    scn = load(SCENARIO)
    types = [(t.name, t.type_name) for t in C.ALL_TOPICS]
    out = []

    def sink(k, payloads):
        stamp = (len(out) // len(types)) * scn.run.Ts_ns   # steps continue across repeats
        out.extend((name, ty, stamp, p) for (name, ty), p in zip(types, payloads))
    while len(out) < n_steps * len(types):
        simulate(scn, 'ekf', True, sink=sink,
                 n_steps=min(scn.run.n_steps, n_steps - len(out) // len(types) - 1))
    return out


def own_write(msgs, path):
    from imftc_common.bag import BagWriter
    with BagWriter(path, overwrite=True) as w:
        for name, ty in dict.fromkeys((m[0], m[1]) for m in msgs[:10]):
            w.add_topic(name, ty)
        write = w.write
        for name, _ty, stamp, data in msgs:
            write(name, stamp, data)


def mcap_write(msgs, path):
    from mcap.writer import CompressionType, Writer

    from imftc_common.bag import DEFAULT_CHUNK_SIZE, message_definition
    with open(path, 'wb') as f:
        w = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
        w.start(profile='ros2', library='bench')
        schemas, chans, seq = {}, {}, {}
        for name, ty in dict.fromkeys((m[0], m[1]) for m in msgs[:10]):
            if ty not in schemas:
                schemas[ty] = w.register_schema(ty, 'ros2msg', message_definition(ty).encode())
            chans[name] = w.register_channel(name, 'cdr', schemas[ty])
            seq[name] = 0
        add = w.add_message
        for name, _ty, stamp, data in msgs:
            seq[name] += 1
            add(chans[name], log_time=stamp, data=data, publish_time=stamp, sequence=seq[name])
        w.finish()


def own_read(path):
    from imftc_common.bag import BagReader
    n = 0
    with BagReader(path) as r:
        for _m in r.messages():
            n += 1
    return n


def mcap_read(path):
    from mcap.reader import make_reader
    n = 0
    with open(path, 'rb') as f:
        for _m in make_reader(f).iter_messages(log_time_order=True):
            n += 1
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench_bag.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=20_000)
    ap.add_argument('--repeat', type=int, default=3)
    a = ap.parse_args(argv)
    if a.steps < 2 or a.repeat < 1:
        print('bench_bag: --steps must be >= 2 and --repeat >= 1', file=sys.stderr)
        return 2
    msgs = _payloads(a.steps)
    times = {k: [] for k in ('own writer', 'mcap writer', 'own reader', 'mcap reader')}
    with tempfile.TemporaryDirectory(prefix='imftc-bench-bag-') as d:
        own, lib = os.path.join(d, 'own.mcap'), os.path.join(d, 'lib.mcap')
        for _ in range(a.repeat):      # interleaved: a change of machine load hits all alike
            for key, fn in (('own writer', lambda: own_write(msgs, own)),
                            ('mcap writer', lambda: mcap_write(msgs, lib)),
                            ('own reader', lambda: own_read(own)),
                            ('mcap reader', lambda: mcap_read(own))):
                t0 = time.perf_counter()
                n = fn()
                times[key].append(time.perf_counter() - t0)
                if n is not None and n != len(msgs):
                    print(f'bench_bag: {key} read {n} of {len(msgs)} messages', file=sys.stderr)
                    return 1
        sizes = os.path.getsize(own), os.path.getsize(lib)
    print(f'{len(msgs)} messages ({a.steps} steps x 10 topics); files: own {sizes[0]} bytes, '
          f'mcap {sizes[1]} bytes')
    for key, ts in times.items():
        print(f'{key}: best {min(ts):.3f} s, median {statistics.median(ts):.3f} s '
              f'({a.repeat} runs: {" ".join(f"{t:.3f}" for t in ts)})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
