"""Replay a bag: republish its messages with their recorded stamps.

    replay.sh BAG [--rate R | --lockstep] [--topics T ...] [--wait S]

* ``--rate R`` (default 1): paced by the recorded clock, R times real time;
* ``--lockstep``: as fast as the subscribers answer: after publishing step k the replayer waits
  until step k's message appears on the answer topic (``--answer``, default the observer's
  /observer/estimate), i.e. until the node under test has consumed the step and produced its
  output. (DDS-level acknowledgements are no substitute: Fast DDS acknowledges on its
  heartbeat period, ~3 s per step - measured.)
* ``--topics``: a subset of the bag's topics (default: all).
* ``--foxglove [PORT]``: the replayer also serves what it publishes to Foxglove clients
  (``imftc_bringup.foxglove_bridge``: cdr channels, decimated by step, the bag's scenario as
  parameters); then it does not wait for ROS subscribers (a viewer may be the only audience).
* progress (``imftc_common.progress``): steps, steps/s and ETA on ``--progress-fd`` (one updating
  line on a terminal, a line per 10 % elsewhere); re-observation sends it to its caller's stderr
  while the replayer's own output goes to a log.
Publishers are raw (the recorded CDR bytes go out unchanged) with the contract's QoS. Before the
first message the replayer waits (at most ``--wait`` s) until every topic has a subscriber.
"""
from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:  # noqa: C901 (one linear sequence)
    ap = argparse.ArgumentParser(prog='replay.sh', description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    g = ap.add_mutually_exclusive_group()
    g.add_argument('--rate', type=float, default=1.0, help='pace: x real time (default 1)')
    g.add_argument('--lockstep', action='store_true', help='wait for subscribers every step')
    ap.add_argument('--topics', nargs='+', default=None)
    ap.add_argument('--answer', default='/observer/estimate',
                    help='with --lockstep: the topic whose step-k message releases step k+1')
    ap.add_argument('--timeout', type=float, default=10.0,
                    help='with --lockstep: s to wait for an answer')
    ap.add_argument('--wait', type=float, default=10.0, help='s to wait for subscribers')
    ap.add_argument('--wait-ready', nargs='+', default=(), metavar='NODE',
                    help='nodes whose start-up barrier must have passed before the first message')
    ap.add_argument('--quiet', action='store_true', help='no progress, no summary')
    ap.add_argument('--progress-fd', type=int, default=2, metavar='FD',
                    help='file descriptor of the progress display (default 2, stderr)')
    ap.add_argument('--label', default='replay', help='name shown on the progress line')
    ap.add_argument('--foxglove', nargs='?', const='8765', default=None, metavar='PORT',
                    help='serve the replay live to Foxglove (default port 8765)')
    ap.add_argument('--foxglove-host', default='127.0.0.1')
    ap.add_argument('--foxglove-rate', type=float, default=50.0, metavar='HZ',
                    help='samples per second of simulation time (default 50)')
    argv = sys.argv[1:] if argv is None else argv
    ros_args = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i:]
    a = ap.parse_args(argv)
    if not a.lockstep and not (a.rate > 0):
        print(f'replay: --rate must be > 0, got {a.rate}', file=sys.stderr)
        return 2
    from imftc_common import contract as C
    from imftc_common.bag import BagError, BagReader
    from imftc_common.progress import Progress
    try:
        reader = BagReader(a.bag)
        in_bag = reader.topics()
    except BagError as e:
        print(f'replay: {e}', file=sys.stderr)
        return 2
    topics = a.topics or [t for t in in_bag]
    missing = [t for t in topics if t not in in_bag]
    if missing:
        print(f'replay: {a.bag}: no topic {", ".join(missing)} (has: {", ".join(in_bag)})',
              file=sys.stderr)
        return 2
    unknown = [t for t in topics if t not in C.BY_NAME]
    if unknown:
        print(f'replay: not a contract topic: {", ".join(unknown)}', file=sys.stderr)
        return 2
    try:
        out = sys.stderr if a.progress_fd == 2 else open(a.progress_fd, 'w', buffering=1,
                                                             closefd=False)
    except OSError as e:
        print(f'replay: --progress-fd {a.progress_fd}: {e.strerror}', file=sys.stderr)
        return 2
    counts = reader.counts()
    n_steps = max(counts[t] for t in topics)     # one message per topic and step
    live = None
    if a.foxglove is not None:
        from imftc_bringup import foxglove_bridge as F
        from imftc_bringup.bagtools import bag_scenario
        from imftc_common.scenario import ScenarioError
        try:
            port = int(a.foxglove) if a.foxglove.lstrip('-').isdigit() else a.foxglove
            with bag_scenario(a.bag) as (scn, _path):
                live = F.serve_run(scn, [C.BY_NAME[t] for t in topics], host=a.foxglove_host,
                                   port=port, rate_hz=a.foxglove_rate)
        except (BagError, ScenarioError, F.BridgeConfigError) as e:
            print(f'replay: --foxglove: {e}', file=sys.stderr)
            return 2
        print(F.serving_line('replay: foxglove', live, a.foxglove_host, len(topics),
                             scn.run.Ts), flush=True)
    import rclpy
    from imftc_common.node_main import close_node
    from rclpy.duration import Duration
    rclpy.init(args=['replay'] + ros_args)
    node = rclpy.create_node('replayer')
    code = 0
    try:
        qos = C.qos_profile()
        pubs = {t: node.create_publisher(C.msg_class(C.BY_NAME[t].type_name), t, qos)
                for t in topics}
        answered = {'stamp': -1}
        if a.lockstep:
            if a.answer not in C.BY_NAME:
                raise RuntimeError(f'--answer: not a contract topic: {a.answer}')
            ans = C.BY_NAME[a.answer]
            dec = C.codec(ans)

            def on_answer(data):
                answered['stamp'] = max(answered['stamp'], dec.decode(bytes(data))[0])
            node.create_subscription(C.msg_class(ans.type_name), ans.name, on_answer, qos,
                                     raw=True)
        from imftc_common.node_main import ReadyBarrier, make_executor
        ex = make_executor()
        ex.add_node(node)
        subs = list(node.subscriptions)
        ReadyBarrier(node, 'replayer').wait(
            ex, lambda: [f'{t} (no subscriber)' for t, p in pubs.items()
                         if p.get_subscription_count() == 0 and live is None]
            + [f'{s.topic_name} (no publisher)' for s in subs if s.get_publisher_count() == 0],
            a.wait_ready, a.wait)
        n = 0
        t_start = time.monotonic()
        t0 = None
        last_stamp = None
        ack = Duration(seconds=10.0)
        progress = None if a.quiet else Progress(n_steps, a.label, file=out)
        steps = 0
        for topic, _type, stamp, data in reader.messages(topics):
            if stamp != last_stamp:
                steps += 1
                if progress is not None:
                    progress.update_to(steps - 1)     # steps fully published so far
            if a.lockstep:
                if last_stamp is not None and stamp != last_stamp:
                    deadline = time.monotonic() + a.timeout
                    while answered['stamp'] < last_stamp:   # bounded wait for the answer
                        if time.monotonic() > deadline:
                            raise RuntimeError(f'no answer on {a.answer} for the step at '
                                               f'{last_stamp * 1e-9:.6f} s within '
                                               f'{a.timeout:.0f} s')
                        ex.spin_once(timeout_sec=0.05)
            else:
                if t0 is None:
                    t0 = (time.monotonic(), stamp)
                due = t0[0] + (stamp - t0[1]) * 1e-9 / a.rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)    # pacing to the recorded clock, not synchronisation
            pubs[topic].publish(bytes(data))
            if live is not None:
                live.forward(topic, stamp, data)
            last_stamp = stamp
            n += 1
        if a.lockstep and last_stamp is not None:
            deadline = time.monotonic() + a.timeout
            while answered['stamp'] < last_stamp and time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
        for p in pubs.values():
            p.wait_for_all_acked(ack)
        if progress is not None:
            progress.update_to(steps)
            progress.close()
        if not a.quiet:
            dt = time.monotonic() - t_start
            print(f'replay: {n} messages on {len(topics)} topics from {a.bag} in {dt:.3f} s',
                  flush=True)
    except KeyboardInterrupt:
        code = 130
    except Exception as e:
        print(f'replay: {e}', file=sys.stderr)
        code = 1
    finally:
        close_node(node)
        if live is not None:
            live.stop()
    return code


if __name__ == '__main__':
    sys.exit(main())
