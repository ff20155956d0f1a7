"""Progress of graphs run in the background (compare_paper.sh): one display line per graph.

    python -m imftc_bringup.progress_watch --scenario FILE --graph LABEL PID OUT LOGS [...]

For each graph (a ``run_graph.sh`` writing its output to OUT and its nodes' logs to the folder
LOGS, run by the process PID, which may run several graphs one after the other) it follows the plant's progress lines (``run_graph.LogWatch``) on an
``imftc_common.progress`` display: on a terminal one updating line per graph, elsewhere a line
per graph and 10 % (at most ~11 per graph). Returns 0 once every graph has ended with
``run_graph: done`` in its output, 1 as soon as one has ended without it (the caller reports
it and stops the others). Not in the paper.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

from imftc_bringup.run_graph import LogWatch
from imftc_common.progress import Progress
from imftc_bringup.scenario import ScenarioError, load


def alive(pid: int) -> bool:
    """True while `pid` runs (a zombie, ended but not yet reaped by its parent, does not)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


class Watched:
    def __init__(self, label, pid, out, logs, n_steps, Ts, position):
        self.label, self.pid, self.out = label, int(pid), pathlib.Path(out)
        self.logs = pathlib.Path(logs)
        self.n_steps = n_steps
        self.progress = Progress(n_steps, label, position=position)
        self.watch = None
        self.Ts = Ts
        self.ended = False

    def poll(self) -> bool:
        """Update the display; False if the graph ended without completing."""
        if self.watch is None:   # the log names depend on the placement: the plant's holds it
            logs = sorted(self.logs.glob('*.log'))
            plant = [p for p in logs if p.name in ('all.log', 'plant.log') or 'plant' in p.name]
            rec = [p for p in logs if p.name == 'all.log' or 'recorder' in p.name]
            if plant:
                self.watch = LogWatch(plant[0], (rec or plant)[0], self.Ts, self.progress,
                                      announce=False)
        if self.watch is not None:
            self.watch.poll()
        running = alive(self.pid)   # before reading: its last line is written before it exits
        try:
            ok = 'run_graph: done' in self.out.read_text(errors='replace')
        except FileNotFoundError:   # not started yet (--sequential: the second graph)
            ok = False
        if ok:
            self.ended = True
            self.progress.update_to(self.n_steps)
            return True
        if running:
            return True
        self.ended = True
        return False   # bars are closed together, in display order (tqdm redraws below)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='progress_watch', description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', required=True)
    ap.add_argument('--graph', nargs=4, action='append', required=True,
                    metavar=('LABEL', 'PID', 'OUT', 'LOGS'))
    ap.add_argument('--period', type=float, default=0.5)
    a = ap.parse_args(argv)
    try:
        scn = load(a.scenario)
    except ScenarioError as e:
        print(f'progress_watch: {e}', file=sys.stderr)
        return 2
    graphs = [Watched(*g, scn.run.n_steps, scn.run.Ts, i) for i, g in enumerate(a.graph)]
    try:
        while True:
            for g in graphs:
                if not g.ended and not g.poll():
                    return 1
            if all(g.ended for g in graphs):
                return 0
            time.sleep(a.period)   # the display's refresh period
    except KeyboardInterrupt:    # the caller's trap stops the graphs
        return 130
    finally:
        for g in graphs:
            g.progress.close()
        sys.stderr.flush()
    return 0


if __name__ == '__main__':
    os.environ.setdefault('PYTHONUNBUFFERED', '1')
    sys.exit(main())
