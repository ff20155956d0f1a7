"""Run the drive as a ROS 2 node graph and record it to an MCAP bag (scripts/run_graph.sh).

    run_graph.sh --scenario FILE --observer lo|ekf|mras [--no-ftc] --out BAG [--realtime F]
                 [--no-failover] [--placement all|none|GROUPS] [--wrap NODE=COMMAND ...] [--quiet]
                 [--logs DIR] [--foxglove [PORT]] [--foxglove-host HOST] [--foxglove-rate HZ]

The processes come from the topology (``imftc_common.topology``): ``--placement`` groups the
graph's nodes into processes (``all``: one component container with every node, the default,
fastest measured here: docs/performance.md; ``none``: one process per node; GROUPS e.g.
``plant+fault_injector+ev,observer_lo+observer_ekf+controller,recorder``). Each group runs as
one ``container`` process in its own process group; ``--wrap NODE=COMMAND`` runs the group that
holds NODE under a command prefix (e.g. ``ip netns exec hostA``: docs/multihost.md).

``--foxglove [PORT]`` (default port 8765, on 127.0.0.1 unless ``--foxglove-host``): the recorder
serves the run live to Foxglove (``imftc_bringup.foxglove_bridge``; every contract topic, cdr,
decimated to ``--foxglove-rate`` Hz of simulation time, default 50). A busy or invalid port is a
one-line error, exit 2, before anything starts. Progress (``imftc_common.progress``): one
updating line on a terminal, a line per 10 % elsewhere, both with steps/s and ETA.

Fail-over (unless ``--no-failover``): a process that dies holding only the active observer
does not stop the run: the standby observer's process gets SIGUSR1 and that observer takes over
(imftc_observers.observer_node); an observer that raises hands over by itself. The standby is
the first other registered observer (lo <-> ekf; mras -> ekf); any further observer runs with
fail-over off. Once both are gone, the run stops as without fail-over.

Every process it started is stopped by it (normal end, failure, Ctrl-C, SIGTERM: SIGINT, 5 s
grace (STOP_GRACE), SIGKILL of the process group; a process still running after the grace is
named on stderr). A process that dies is noticed within 0.1 s: the run stops
and the error names the nodes it held. Exit codes: 0 done, 1 a node failed, 2 bad arguments,
130 interrupted.
"""
from __future__ import annotations

import argparse
import math
import os
import pathlib
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time

from imftc_common import contract as C
from imftc_common import topology as T

DEFAULT_PLACEMENT = 'all'
FOXGLOVE_PORT = 8765
ROOT = pathlib.Path(os.environ.get('IMFTC_ROOT', pathlib.Path(__file__).resolve().parents[3]))


class Usage(Exception):
    """Bad arguments: one line, exit 2."""


class Group:
    """One process of the graph: the nodes it holds, its command, its log."""

    def __init__(self, nodes, cmd, log: pathlib.Path):
        self.nodes = nodes
        self.label = '+'.join(nodes)
        self.cmd = cmd
        self.log = log
        self.proc = None
        self.rc = None

    def start(self, env):
        fh = open(self.log, 'wb')
        self.proc = subprocess.Popen(self.cmd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        fh.close()

    def poll(self):
        if self.rc is None and self.proc is not None:
            self.rc = self.proc.poll()
        return self.rc

    def signal(self, sig):
        if self.proc is not None:
            try:
                os.killpg(self.proc.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass

    def describe(self) -> str:
        if len(self.nodes) == 1:
            return f"node '{self.nodes[0]}'"
        return f"process holding nodes {', '.join(self.nodes)}"

    def why(self) -> str:
        """The line of its log that says why it stopped."""
        try:
            lines = [ln for ln in self.log.read_text(errors='replace').splitlines() if ln.strip()]
        except FileNotFoundError:
            return 'no output'
        names = '|'.join(map(re.escape, self.nodes))
        pick = [ln for ln in lines if re.search(rf'error|exception|traceback|^({names}):', ln,
                                                re.IGNORECASE)]
        return (pick or lines or ['no output'])[-1]


class _Parser(argparse.ArgumentParser):
    def error(self, message):   # one line, exit 2, no usage dump
        raise Usage(message)


def parse(argv):
    ap = _Parser(prog='run_graph.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', required=True)
    ap.add_argument('--observer', required=True)
    ap.add_argument('--no-ftc', action='store_true')
    ap.add_argument('--no-failover', action='store_true',
                    help='a stopped active observer stops the run (no standby take-over)')
    ap.add_argument('--out', required=True)
    ap.add_argument('--realtime', default='0')
    ap.add_argument('--placement', default=DEFAULT_PLACEMENT)
    ap.add_argument('--wrap', action='append', default=[], metavar='NODE=COMMAND')
    ap.add_argument('--quiet', action='store_true')
    ap.add_argument('--foxglove', nargs='?', const=str(FOXGLOVE_PORT), default=None,
                    metavar='PORT')
    ap.add_argument('--foxglove-host', default=None)
    ap.add_argument('--foxglove-rate', default=None, metavar='HZ')
    ap.add_argument('--logs', default=None,
                    help='directory of the process logs (default: next to the bag, BAG.logs)')
    ap.add_argument('--null', action='store_true', help=argparse.SUPPRESS)  # bench baseline
    ap.add_argument('--set', action='append', default=[], metavar='NODE:PARAM:=VALUE',
                    help='an extra parameter of one node (e.g. a test\'s fault injection)')
    a = ap.parse_args(argv)
    from imftc_observers.registry import name_error, observer_types
    err = name_error(a.observer)
    if err:
        raise Usage(err)
    # the one observer that takes over from the active one on a failure (the first other one
    # in registry order): only these two fail over, so a failure never activates two standbys;
    # none when only one observer is registered
    a.standby = None if a.no_failover else next(
        (o for o in observer_types() if o != a.observer), None)
    if not pathlib.Path(a.scenario).is_file():
        raise Usage(f'scenario file not found: {a.scenario}')
    from imftc_bringup.scenario import ScenarioError, load
    try:
        scn = load(a.scenario)
    except ScenarioError as e:
        raise Usage(str(e)) from None
    a.n_steps, a.Ts = scn.run.n_steps, scn.run.Ts
    given = a.realtime
    try:
        a.realtime = float(given)
    except ValueError:
        a.realtime = -1.0
    if not (math.isfinite(a.realtime) and a.realtime >= 0):
        raise Usage(f"--realtime needs a number >= 0, got '{given}'")
    try:
        a.groups = T.placement(a.placement)
    except T.PlacementError as e:
        raise Usage(str(e)) from None
    for spec in a.set:
        node, _sep, rest = spec.partition(':')
        if node not in T.BY_NAME or ':=' not in rest or not rest.split(':=')[0]:
            raise Usage(f"--set '{spec}': expected NODE:PARAM:=VALUE with NODE one of "
                        f"{', '.join(T.BY_NAME)}")
    check_foxglove(a)
    a.wraps = {}
    for w in a.wrap:
        node, sep, cmd = w.partition('=')
        if not sep or node not in T.BY_NAME or not cmd.strip():
            raise Usage(f"--wrap '{w}': expected NODE=COMMAND with NODE one of "
                        f"{', '.join(T.BY_NAME)}")
        a.wraps[node] = shlex.split(cmd)
    for g in a.groups:
        prefixes = {tuple(a.wraps[n]) for n in g if n in a.wraps}
        if len(prefixes) > 1:
            raise Usage(f"--wrap: nodes {'+'.join(g)} run in one process and cannot have "
                        'different wraps (choose another --placement)')
    return a


def check_foxglove(a) -> None:
    """Validate the live-view options; the port must be free now (nothing started yet)."""
    from imftc_bringup import foxglove_bridge as F
    if a.foxglove is None:
        if a.foxglove_host is not None or a.foxglove_rate is not None:
            raise Usage('--foxglove-host/--foxglove-rate need --foxglove')
        return
    try:
        a.foxglove = int(a.foxglove)
    except ValueError:
        raise Usage(f"--foxglove: port must be an integer 0..65535, got '{a.foxglove}'") from None
    a.foxglove_host = a.foxglove_host or F.DEFAULT_HOST
    try:
        a.foxglove_rate = float(a.foxglove_rate or F.DEFAULT_RATE_HZ)
    except ValueError:
        raise Usage(f"--foxglove-rate: not a number: '{a.foxglove_rate}'") from None
    try:
        F.check_port_free(a.foxglove_host, a.foxglove)
        F.decimation(1e-4, a.foxglove_rate)
    except F.BridgeConfigError as e:
        raise Usage(f'--foxglove: {e}') from None


def node_params(a, scenario: str, out: str) -> dict:
    """Per-node parameters of this run (the rest comes from ros_ws/params/graph.yaml)."""
    progress = os.environ.get('IMFTC_PROGRESS_PERIOD', '0.5')
    p = {'recorder': {'out': out},
         'plant': {'realtime_factor': f'{a.realtime:.6f}', 'progress_period': progress,
                   'wait_ready': '[' + ','.join(T.wait_ready()) + ']'},
         'controller': {'ftc': 'false' if a.no_ftc else 'true'}}
    if a.foxglove is not None:
        p['recorder'].update({'foxglove_port': str(a.foxglove), 'foxglove_host': a.foxglove_host,
                              'foxglove_rate_hz': repr(a.foxglove_rate)})
    # A process death can be failed over only where an observer has a process of its own
    # (run_graph signals the standby's process); only then does the standby follow the
    # estimates, which costs a delivery per step (docs/performance.md).
    alone = {g[0] for g in a.groups if len(g) == 1}
    follow = not a.no_failover and any(i.role is T.OBSERVER and i.name in alone for i in T.GRAPH)
    for inst in T.GRAPH:
        if inst.role is T.OBSERVER:
            o = inst.params['observer']
            p[inst.name] = {'observer': o, 'active': 'true' if o == a.observer else 'false',
                            'failover': 'true' if o in (a.observer, a.standby) else 'false',
                            'follow_estimates': 'true' if follow else 'false'}
            if follow:
                # the two fail-over observers (active and standby) subscribe to the estimate
                # too: the active one must wait for them AND the graph's subscribers, or the
                # barrier could pass before the recorder matched (measured: a chaos round lost
                # steps 0-19 of the estimate)
                n = len(T.subscribers(C.ESTIMATE.name)) + (1 if a.standby is None else 2)
                p[inst.name]['min_subscribers'] = str(n)
    for inst in T.GRAPH:
        if inst.role is not T.RECORDER:
            p.setdefault(inst.name, {})['null_compute'] = 'true' if a.null else 'false'
    return p


def build_groups(a, scenario: str, out: str, logs: pathlib.Path):
    exe = ROOT / 'ros_ws' / 'install' / 'imftc_bringup' / 'lib' / 'imftc_bringup' / 'container'
    params = ROOT / 'ros_ws' / 'params' / 'graph.yaml'
    per_node = node_params(a, scenario, out)
    groups = []
    for nodes in a.groups:
        wrap = next((a.wraps[n] for n in nodes if n in a.wraps), [])
        cmd = [*wrap, str(exe), '--nodes', ','.join(nodes), '--ros-args',
               '--params-file', str(params), '-p', f'scenario:={scenario}']
        for n in nodes:
            for k, v in per_node.get(n, {}).items():
                cmd += ['-p', f'{n}:{k}:={v}']
            cmd += [x for spec in a.set if spec.partition(':')[0] == n for x in ('-p', spec)]
        label = '+'.join(nodes) if len(nodes) < len(T.GRAPH) else 'all'
        groups.append(Group(nodes, cmd, logs / f'{label}.log'))
    return groups


class LogWatch:
    """What the launcher shows of the nodes' logs: the plant's progress (simulated time) on the
    progress display, and once, the live-view address the recorder serves."""

    PROGRESS = re.compile(r'progress: t = ([0-9.]+) /')
    SERVING = re.compile(r'foxglove: serving (ws://\S+)')

    def __init__(self, plant_log, recorder_log, Ts: float, progress, announce: bool = True):
        self.plant_log, self.recorder_log = plant_log, recorder_log
        self.Ts = Ts
        self.progress = progress
        self.url = None if announce else ''
        self._pos = 0

    def poll(self) -> None:
        try:
            with open(self.plant_log, 'rb') as f:   # only the lines appended since last time
                f.seek(self._pos)
                data = f.read()
        except FileNotFoundError:
            data = b''
        cut = data.rfind(b'\n') + 1
        self._pos += cut
        times = self.PROGRESS.findall(data[:cut].decode(errors='replace'))
        if times and self.progress is not None:
            self.progress.update_to(round(float(times[-1]) / self.Ts))
        if self.url is None:
            try:
                m = self.SERVING.search(self.recorder_log.read_text(errors='replace'))
            except FileNotFoundError:
                m = None
            if m:
                self.url = m.group(1)
                line = (f'run_graph: live view in Foxglove: {self.url} (layout: '
                        'ros_ws/foxglove/imftc_layout.json)')
                if self.progress is not None:
                    self.progress.write(line)
                else:
                    print(line, file=sys.stderr, flush=True)


# SIGINT, then this grace, then SIGKILL of the process group: the bound of every stop
# (tests/conftest.py STOP_BOUND is derived from it)
STOP_GRACE = 5.0


def stop_all(groups, grace: float = STOP_GRACE) -> list:
    """Stop every group: SIGINT, `grace` seconds, SIGKILL. Returns the descriptions of the
    groups that were still running at the end of the grace (and were killed): named on stderr,
    because a node that ignores SIGINT is a defect to find, not a slow machine to hide."""
    for g in groups:
        if g.poll() is None:
            g.signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    for g in groups:
        while g.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
    killed = [g.describe() for g in groups if g.poll() is None]
    if killed:
        print(f"run_graph: {', '.join(killed)} still running {grace:g} s after SIGINT: "
              'SIGKILL', file=sys.stderr, flush=True)
    for g in groups:
        g.signal(signal.SIGKILL)   # the whole group, stragglers included
        if g.proc is not None:
            try:
                g.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                pass
    return killed


def exit_text(rc: int) -> str:
    if rc < 0:
        try:
            return f'was killed by {signal.Signals(-rc).name}'
        except ValueError:
            return f'was killed by signal {-rc}'
    return f'exited with code {rc}'


def main(argv=None) -> int:  # noqa: C901 (one linear supervision loop)
    argv = sys.argv[1:] if argv is None else argv
    try:
        a = parse(argv)
    except Usage as e:
        print(f'run_graph: {e}', file=sys.stderr)
        return 2
    scenario = str(pathlib.Path(a.scenario).resolve())
    out = pathlib.Path(a.out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.logs:   # the user's directory: the logs are written into it, nothing is removed
        logs = pathlib.Path(a.logs).resolve()
        logs.mkdir(parents=True, exist_ok=True)
    else:
        logs = out.with_suffix('.logs')
        shutil.rmtree(logs, ignore_errors=True)
        logs.mkdir(parents=True)
    groups = build_groups(a, scenario, str(out), logs)
    stopping = {'sig': None}

    def on_signal(sig, _frame):
        stopping['sig'] = sig
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    t0 = time.monotonic()
    if not a.quiet:
        print(f"run_graph: domain {os.environ.get('ROS_DOMAIN_ID', '0')}, scenario "
              f"{pathlib.Path(scenario).name}, observer {a.observer}, ftc {not a.no_ftc}, "
              f"placement {a.placement} ({len(groups)} process(es)) -> {out}", file=sys.stderr)
    env = dict(os.environ)
    progress = watch = None
    if not a.quiet:
        from imftc_common.progress import Progress
        progress = Progress(a.n_steps, 'run_graph')
    if progress is not None or a.foxglove is not None:   # the address is said even if --quiet
        watch = LogWatch(next(g.log for g in groups if 'plant' in g.nodes),
                         next(g.log for g in groups if 'recorder' in g.nodes), a.Ts, progress,
                         announce=a.foxglove is not None)
    # fail-over: which observer is active and which could take over (None: no one left)
    state = {'active': a.observer, 'standby': a.standby}
    failed_over = []

    def failover_target(g):
        """The group holding the standby observer, if `g` held only the active one."""
        if state['standby'] is None or g.nodes != [f"observer_{state['active']}"]:
            return None
        target = next(h for h in groups if f"observer_{state['standby']}" in h.nodes)
        return target if target.poll() is None else None

    def fail(text):   # the progress line first: the error is the last line a user sees
        if progress is not None:
            progress.close()
        print(f'run_graph: {text}', file=sys.stderr)

    try:
        for g in groups:
            g.start(env)
        while True:
            if stopping['sig'] is not None:
                print('run_graph: interrupted, stopping all nodes', file=sys.stderr)
                stop_all(groups)
                return 130
            for g in groups:
                rc = g.poll()
                if rc is None or rc == 0 and 'recorder' not in g.nodes or g in failed_over:
                    continue   # running, or done with its last step before the recorder
                standby = failover_target(g) if rc != 0 else None
                if standby is not None:
                    # the process held only the active observer: the standby takes over
                    print(f'run_graph: {g.describe()} {exit_text(rc)}: {g.why()}: failing over '
                          f"to observer_{state['standby']}",
                          file=sys.stderr)
                    standby.signal(signal.SIGUSR1)
                    failed_over.append(g)
                    state['active'], state['standby'] = state['standby'], None
                    continue
                if rc != 0:
                    fail(f'{g.describe()} {exit_text(rc)}: {g.why()} (log: {g.log})')
                    stop_all(groups)
                    return 1
                # the recorder has every step: the others finish on their own (bounded wait)
                deadline = time.monotonic() + 10.0
                while any(h.poll() is None for h in groups) and time.monotonic() < deadline:
                    time.sleep(0.05)
                failed = [h for h in groups if h.poll() not in (None, 0) and h not in failed_over]
                stop_all(groups)
                if failed:
                    h = failed[0]
                    fail(f'{h.describe()} {exit_text(h.rc)}: {h.why()} (log: {h.log})')
                    return 1
                if progress is not None:
                    progress.update_to(a.n_steps)
                    progress.close()
                    print(f'run_graph: done in {time.monotonic() - t0:.0f} s -> {out}',
                          file=sys.stderr)
                return 0
            if watch is not None:
                watch.poll()
            time.sleep(0.1)
    finally:
        stop_all(groups)
        if progress is not None:
            progress.close()


if __name__ == '__main__':
    sys.exit(main())
