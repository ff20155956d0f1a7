"""Soak benchmark: a long run through the graph, sampling every node's RSS and open fds.

Not in the paper (issue 10, item 6). Runs ``run_graph.sh`` on the smoke scenario stretched to
``--steps`` steps (the reference holds its last value, the sensor fault stays on), recorder
included, and every ``--period`` seconds reads ``/proc/<pid>/status`` (VmRSS) and
``/proc/<pid>/fd`` of every node process of the run. At the end it prints, per node, the RSS and
fd count at the end of the warm-up (``--warmup`` steps, default 10 % of the run) and their peak
after it, the growth between them, and the targets: RSS growth <= 5 %, fd growth 0. A benchmark,
not a test: it prints figures and exits 0 when the run completed (1 if it failed), whatever the
figures. The samples are kept as CSV (``--csv``).
"""
from __future__ import annotations

import argparse
import os
import pathlib
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(os.environ.get('IMFTC_ROOT', pathlib.Path(__file__).resolve().parents[3]))


def node_processes(marker: str):
    """{label: pid} of the node processes whose command line contains `marker` (the run's
    scenario path); label: the node name, or the nodes a container holds joined by '+'."""
    out = {}
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            args = open(f'/proc/{pid}/cmdline', 'rb').read().split(b'\0')
        except OSError:
            continue
        args = [a.decode(errors='replace') for a in args]
        if not any(marker in a for a in args):
            continue
        if '--nodes' in args:
            nodes = args[args.index('--nodes') + 1].split(',')
            out['all' if len(nodes) >= 7 else '+'.join(nodes)] = int(pid)
        else:
            names = [a.split(':=', 1)[1] for a in args if a.startswith('__node:=')]
            if names:
                out[names[0]] = int(pid)
    return out


def plant_log(logs: pathlib.Path):
    """The log of the process holding the plant (run_graph: one log per process)."""
    for log in sorted(logs.glob('*.log')):
        if log.stem == 'all' or 'plant' in log.stem.split('+'):
            return log
    return logs / 'plant.log'


def sample(pid: int):
    """(RSS in kB, open fds) of `pid`, or None once it is gone."""
    try:
        with open(f'/proc/{pid}/status') as f:
            rss = next(int(ln.split()[1]) for ln in f if ln.startswith('VmRSS:'))
        fds = len(os.listdir(f'/proc/{pid}/fd'))
    except (OSError, StopIteration):
        return None
    return rss, fds


def plant_step(log: pathlib.Path, Ts: float) -> int:
    """Latest step the plant reported in its progress lines (0 before the first)."""
    try:
        lines = [ln for ln in log.read_text(errors='replace').splitlines()
                 if 'progress: t = ' in ln]
    except FileNotFoundError:
        return 0
    if not lines:
        return 0
    return round(float(lines[-1].split('progress: t = ')[1].split()[0]) / Ts)


def main(argv=None) -> int:  # noqa: C901 (one linear benchmark)
    ap = argparse.ArgumentParser(prog='bench_soak.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=1_000_000)
    from imftc_observers.registry import observer_types
    ap.add_argument('--observer', default='ekf', choices=tuple(observer_types()))
    ap.add_argument('--period', type=float, default=5.0, help='sampling period [s]')
    ap.add_argument('--warmup', type=int, default=None,
                    help='steps before the baseline sample (default 10 %% of --steps)')
    ap.add_argument('--placement', default=None,
                    help='run_graph.sh --placement (default: its own, the fastest)')
    ap.add_argument('--dir', default=None, help='work directory (default: a temporary one)')
    ap.add_argument('--csv', default=None, help='write the samples here')
    ap.add_argument('--keep-bag', action='store_true', help='keep the (large) bag')
    a = ap.parse_args(argv)
    if a.steps < 1000 or a.period <= 0:
        print('bench_soak: --steps must be >= 1000 and --period > 0', file=sys.stderr)
        return 2
    import tempfile
    work = pathlib.Path(a.dir or tempfile.mkdtemp(prefix='imftc-soak-'))
    work.mkdir(parents=True, exist_ok=True)
    smoke = (ROOT / 'ros_ws' / 'scenarios' / 'smoke.yaml').read_text()
    Ts = 2.0e-4
    assert 'duration: 1.0' in smoke and 'Ts: 2.0e-4' in smoke
    scenario = work / 'soak.yaml'
    scenario.write_text(smoke.replace('duration: 1.0', f'duration: {a.steps * Ts!r}')
                        .replace('name: smoke', 'name: soak'))
    bag = work / 'soak.mcap'
    warmup = a.warmup if a.warmup is not None else a.steps // 10
    cmd = ['bash', str(ROOT / 'scripts' / 'run_graph.sh'), '--scenario', str(scenario),
           '--observer', a.observer, '--out', str(bag), '--quiet']
    if a.placement:
        cmd += ['--placement', a.placement]
    env = dict(os.environ, IMFTC_PROGRESS_PERIOD=str(min(a.period, 2.0)))
    log = open(work / 'run_graph.out', 'wb')
    t0 = time.monotonic()
    g = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                         env=env, start_new_session=True)
    print(f'bench_soak: {a.steps} steps, observer {a.observer}, placement '
          f'{a.placement or "run_graph default"}, sampling every {a.period:g} s -> {work}',
          flush=True)
    rows = []          # (t, step, node, rss_kB, fds)
    next_print = t0
    try:
        while g.poll() is None:
            now = time.monotonic()
            k = plant_step(plant_log(work / 'soak.logs'), Ts)
            for name, pid in sorted(node_processes(str(scenario)).items()):
                s = sample(pid)
                if s is not None:
                    rows.append((now - t0, k, name, s[0], s[1]))
            if now >= next_print:
                total = sum(r[3] for r in rows if r[0] == now - t0)
                print(f'bench_soak: t = {now - t0:6.0f} s, step {k:8d} / {a.steps}, RSS of all '
                      f'nodes {total / 1024:.0f} MB', flush=True)
                next_print = now + 60.0
            # bounded: the run itself is watched by run_graph (stall timeouts)
            try:
                g.wait(timeout=a.period)
            except subprocess.TimeoutExpired:
                pass
    except KeyboardInterrupt:
        os.killpg(g.pid, signal.SIGINT)
        try:
            g.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(g.pid, signal.SIGKILL)
            g.wait(timeout=20)
        print('bench_soak: interrupted', file=sys.stderr)
        return 130
    finally:
        log.close()
        if not a.keep_bag and bag.exists():
            bag.unlink()
    wall = time.monotonic() - t0
    rc = g.returncode
    if a.csv:
        with open(a.csv, 'w') as f:
            f.write('t_s,step,node,rss_kB,fds\n')
            f.writelines(f'{t:.1f},{k},{n},{r},{d}\n' for t, k, n, r, d in rows)
    text = (work / 'run_graph.out').read_text(errors='replace').strip()
    if rc != 0:
        print(f'bench_soak: the run failed (exit {rc}): {text.splitlines()[-1] if text else ""}',
              file=sys.stderr)
    print(f'bench_soak: {a.steps} steps in {wall:.0f} s wall ({a.steps / wall:.0f} steps/s '
          f'with start-up), {len(rows)} samples, warm-up {warmup} steps')
    print(f'{"process":16s} {"RSS warm-up":>12s} {"RSS peak":>9s} {"growth":>8s} '
          f'{"fds warm-up":>11s} {"fds peak":>8s} {"growth":>7s}')
    worst_rss, worst_fd = 0.0, 0
    for name in sorted({r[2] for r in rows}):
        mine = [r for r in rows if r[2] == name]
        after = [r for r in mine if r[1] >= warmup]
        if len(after) < 2:
            print(f'{name:16s} (fewer than 2 samples after the warm-up: run longer)')
            continue
        # the peak after the warm-up, not the last sample (that one may be taken during the
        # shutdown, when memory and fds are being released)
        base = after[0]
        rss_peak = max(r[3] for r in after)
        fd_peak = max(r[4] for r in after)
        g_rss = 100.0 * (rss_peak - base[3]) / base[3]
        g_fd = fd_peak - base[4]
        worst_rss, worst_fd = max(worst_rss, g_rss), max(worst_fd, g_fd)
        print(f'{name:16s} {base[3] / 1024:9.1f} MB {rss_peak / 1024:6.1f} MB {g_rss:+7.2f}% '
              f'{base[4]:11d} {fd_peak:8d} {g_fd:+7d}')
    print(f'bench_soak: worst RSS growth after warm-up {worst_rss:+.2f} % (target <= 5 %), '
          f'worst fd growth {worst_fd:+d} (target 0)')
    return 0 if rc == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
