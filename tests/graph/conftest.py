"""launch_testing-style fixtures: real node processes, private ROS domains, guaranteed teardown.

Every process is started in its own process group and stopped by the fixture that started it
(SIGINT, bounded wait, then SIGKILL), whatever the test's outcome. Each test gets its own
ROS_DOMAIN_ID (from IMFTC_TEST_DOMAIN_BASE, default 120, plus a per-test counter) and
localhost-only discovery, so that tests, parallel CI jobs and a developer's running graph never
see each other. Every wait is a bounded poll of a condition.
"""
from __future__ import annotations

import itertools
import os
import pathlib
import signal
import subprocess
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SMOKE = ROOT / 'ros_ws' / 'scenarios' / 'smoke.yaml'
_domains = itertools.count(int(os.environ.get('IMFTC_TEST_DOMAIN_BASE', '120')))


# How long a stopped run may take to end, in a test: run_graph's escalation (SIGINT to every
# process, STOP_GRACE, SIGKILL of the process group) plus 5 s for the kill and the reaping on a
# loaded machine. Past it run_graph hangs (a defect); below it the run stopped as designed. The
# issue-10 target (2 s after a node dies) is a speed figure: the chaos test prints the measured
# maximum, and a node that needs the SIGKILL is named on run_graph's stderr.
from imftc_bringup.run_graph import STOP_GRACE  # noqa: E402

STOP_BOUND = STOP_GRACE + 5.0


def wait_until(predicate, timeout: float, what: str, poll: float = 0.05):
    """Poll `predicate` until it returns a truthy value; fail the test after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:.0f} s waiting for {what}')
        time.sleep(poll)


class Proc:
    """A process in its own process group, with its output in a log file."""

    def __init__(self, args, env, log: pathlib.Path, cwd=ROOT):
        self.args = [str(a) for a in args]
        self.log = log
        self._fh = open(log, 'wb')
        self.p = subprocess.Popen(self.args, env=env, cwd=cwd, stdout=self._fh,
                                  stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  start_new_session=True)

    @property
    def pid(self):
        return self.p.pid

    def text(self) -> str:
        self._fh.flush()
        return self.log.read_text(errors='replace')

    def alive(self) -> bool:
        return self.p.poll() is None

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    def signal(self, sig) -> None:
        try:
            os.killpg(self.p.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, grace: float = 5.0) -> None:
        if self.alive():
            self.signal(signal.SIGINT)
            try:
                self.p.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                pass
        self.signal(signal.SIGKILL)   # the whole group, stragglers included
        try:
            self.p.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            pass
        self._fh.close()


@pytest.fixture
def ros_env(tmp_path):
    """Environment of one test: the project's env (scripts/env.sh) and a private domain."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(next(_domains) % 230)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture
def procs(tmp_path, ros_env):
    """Start processes with `procs.start(name, args)`; all are stopped at teardown."""
    started = []

    class Starter:
        env = ros_env
        dir = tmp_path

        def start(self, name, args, env=None):
            p = Proc(args, env or ros_env, tmp_path / f'{name}.out')
            started.append(p)
            return p

    yield Starter()
    for p in reversed(started):
        p.stop()


def script(name: str) -> str:
    return str(ROOT / 'scripts' / name)


def node_exe(pkg: str, exe: str) -> str:
    return str(ROOT / 'ros_ws' / 'install' / pkg / 'lib' / pkg / exe)


def plant_progress(log: pathlib.Path) -> float:
    """Latest simulated time the plant reported (its progress lines), or -1."""
    try:
        lines = [ln for ln in log.read_text(errors='replace').splitlines() if 'progress: t = ' in ln]
    except FileNotFoundError:
        return -1.0
    if not lines:
        return -1.0
    return float(lines[-1].split('progress: t = ')[1].split()[0])


def group_log(bag: pathlib.Path, node: str) -> pathlib.Path:
    """The log of the process that holds `node` in the run recording `bag` (run_graph.sh writes
    one log per process: <bag>.logs/<node>+<node>....log, or all.log for one container)."""
    logs = bag.with_suffix('.logs')
    for log in sorted(logs.glob('*.log')):
        if log.stem == 'all' or node in log.stem.split('+'):
            return log
    return logs / f'{node}.log'    # not yet created: callers poll


def graph_processes(launcher_pid: int) -> dict:
    """{pid: [node names]} of the container processes the launcher (run_graph) started."""
    out = subprocess.run(['pgrep', '-P', str(launcher_pid)], capture_output=True, text=True)
    found = {}
    for p in out.stdout.split():
        try:
            argv = open(f'/proc/{p}/cmdline', 'rb').read().split(b'\0')
        except FileNotFoundError:
            continue
        if b'--nodes' in argv:
            found[int(p)] = argv[argv.index(b'--nodes') + 1].decode().split(',')
    return found


def alive(pids):
    """The pids of `pids` still running."""
    out = []
    for p in pids:
        try:
            os.kill(p, 0)
            out.append(p)
        except ProcessLookupError:
            pass
    return out
