"""Campaigns: LO-FTC against EKF-FTC over many conditions, run on Dask (scripts/campaign.sh).

    campaign.sh --spec FILE --out DIR [--workers N] [--scheduler tcp://HOST:8786] [--keep-bags]

A campaign spec (YAML, validated like a scenario; ros_ws/campaigns/) names a base scenario and
axes over any scenario key; every point of the campaign is the base scenario with one value per
axis, and every point is run in every variant (observer x FTC on/off) plus, per observer, a
fault-free twin (the same scenario and seed without its non-noise faults, FTC off): the
reference of the fault-induced deviation RMS(omega - omega_twin) after onset (report.py's
``fault_dev_rmse``).

    campaign:
      name: robustness
      base: ../scenarios/paper.yaml        # relative to the spec file
      sampling: grid                        # grid (cartesian product) | random
      samples: 64                           # random: number of points (distinct ones when
                                            # every axis has values: drawn from the grid)
      seed: 1                               # random: the sampler's seed
      observers: [lo, ekf]
      ftc: [true, false]
      twin: true
      set: {scenario.duration: 8.0}         # applied to every point
    axes:
      - {key: parameter_change.Rs_factor, values: [1.0, 1.5]}
      - {key: reference.points, label: profile, names: [ramp, low],
         values: [[[0, 0], [2, 100]], [[0, 0], [1, 5]]]}      # names: shown in table and report
      - {key: [parameter_change.Rs_factor, parameter_change.Rr_factor], values: [1.0, 2.0]}
      - {key: 'faults.sensor[3].components[0].frequency_hz', range: [10.0, 40.0]}  # random

A key is a dotted path with list indices into the scenario file; a list of keys is one axis
whose value goes to all of them (e.g. Rs and Rr together). ``range`` (uniform) is for random
sampling only. Every point is validated by the scenario schema before any run starts: an unknown
key, an empty axis or a value the schema rejects is a one-line error naming the axis.

Each run is the monolithic simulator (the oracle the graph equals bit for bit), measured by
report.py's metrics. Runs are Dask tasks (an embedded LocalCluster, one single-threaded worker
process per core, or an existing cluster with --scheduler); each finished run is written at once
to DIR/runs/<key>.json (atomically), so a killed campaign rerun with the same --out redoes no
finished run and loses none; DIR/results.parquet (one row per run, sorted by point and variant)
is written from those files at the end. A run that fails (scenario rejected, simulator error,
divergence) is a row with its status and message. Two campaigns with the same spec give the
same table except the ``wall_s`` column.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import pathlib
import re
import sys
import time

import numpy as np

SPEC_KEYS = {'name', 'base', 'sampling', 'samples', 'seed', 'observers', 'ftc', 'twin', 'set'}
AXIS_KEYS = {'key', 'values', 'range', 'label', 'names'}


class SpecError(ValueError):
    """A campaign spec that cannot be run: one line naming the file and key."""


# ---------------------------------------------------------------------------------------------
# Scenario keys: 'faults.sensor[3].components[0].frequency_hz'
# ---------------------------------------------------------------------------------------------
_TOKEN = re.compile(r'([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)')


def parse_key(key: str):
    """Path tokens of a scenario key: str (mapping key) and int (list index)."""
    out = []
    for part in key.split('.'):
        m = _TOKEN.fullmatch(part)
        if not m:
            raise ValueError(f"'{key}': not a scenario key (dotted names, [i] for list items)")
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r'\[(\d+)\]', m.group(2))]
    return out


def set_key(data: dict, key: str, value) -> None:
    """Set `key` in the nested scenario mapping `data` (missing mappings are created)."""
    path = parse_key(key)
    node = data
    for here, nxt in zip(path[:-1], path[1:]):
        if isinstance(here, int):
            if not isinstance(node, list) or here >= len(node):
                raise ValueError(f"'{key}': no list item [{here}] in the base scenario")
            node = node[here]
            continue
        if not isinstance(node, dict):
            raise ValueError(f"'{key}': '{here}' is not inside a mapping")
        if node.get(here) is None:
            node[here] = [] if isinstance(nxt, int) else {}
        node = node[here]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ValueError(f"'{key}': no list item [{last}] in the base scenario")
    elif not isinstance(node, dict):
        raise ValueError(f"'{key}': '{last}' is not inside a mapping")
    node[last] = copy.deepcopy(value)


# ---------------------------------------------------------------------------------------------
# Spec
# ---------------------------------------------------------------------------------------------
class Spec:
    """A validated campaign spec and its points."""

    def __init__(self, path):
        import yaml
        from imftc_bringup.scenario import ScenarioError, parse
        from imftc_common import contract as C
        p = pathlib.Path(path)
        self.path = p
        name = p.name
        if not p.is_file():
            raise SpecError(f'{path}: campaign spec not found')
        try:
            data = yaml.safe_load(p.read_text())
        except yaml.YAMLError as e:
            raise SpecError(f'{name}: not valid YAML: {getattr(e, "problem", e)}') from None
        try:
            if not isinstance(data, dict) or set(data) - {'campaign', 'axes'}:
                raise ValueError('top level: expected the sections campaign and axes')
            c = data.get('campaign')
            if not isinstance(c, dict):
                raise ValueError('campaign: missing section')
            for k in c:
                if k not in SPEC_KEYS:
                    raise ValueError(f'campaign.{k}: unknown key (allowed: '
                                     f'{", ".join(sorted(SPEC_KEYS))})')
            self.name = str(c.get('name', p.stem))
            if 'base' not in c:
                raise ValueError('campaign.base: required (the base scenario file)')
            self.base_path = (p.parent / str(c['base'])).resolve()
            if not self.base_path.is_file():
                raise ValueError(f'campaign.base: scenario file not found: {self.base_path}')
            self.base = yaml.safe_load(self.base_path.read_text())
            self.sampling = c.get('sampling', 'grid')
            if self.sampling not in ('grid', 'random'):
                raise ValueError(f"campaign.sampling: expected 'grid' or 'random', "
                                 f'got {self.sampling!r}')
            self.samples = c.get('samples', 0)
            self.seed = c.get('seed', 0)
            for k in ('samples', 'seed'):
                v = c.get(k, 0)
                if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                    raise ValueError(f'campaign.{k}: expected an integer >= 0, got {v!r}')
            if self.sampling == 'random' and self.samples < 1:
                raise ValueError('campaign.samples: random sampling needs samples >= 1')
            self.observers = list(c.get('observers', list(C.OBSERVER_NAMES)))
            bad = [o for o in self.observers if o not in C.OBSERVER_NAMES]
            if not self.observers or bad:
                raise ValueError(f'campaign.observers: expected some of '
                                 f'{", ".join(C.OBSERVER_NAMES)}, got {c.get("observers")!r}')
            self.ftc = list(c.get('ftc', [True, False]))
            if not self.ftc or any(not isinstance(f, bool) for f in self.ftc):
                raise ValueError(f'campaign.ftc: expected a list of true/false, got {self.ftc!r}')
            self.twin = c.get('twin', True)
            if not isinstance(self.twin, bool):
                raise ValueError(f'campaign.twin: expected true/false, got {self.twin!r}')
            fixed = c.get('set') or {}
            if not isinstance(fixed, dict):
                raise ValueError('campaign.set: expected a mapping of scenario keys to values')
            for k, v in fixed.items():
                set_key(self.base, k, v)
            self.axes = self._axes(data.get('axes'))
            self.points = self._points()
        except ValueError as e:
            raise SpecError(f'{name}: {e}') from None
        # every point must pass the scenario schema before anything runs
        self.scenarios = []
        for i, pt in enumerate(self.points):
            try:
                self.scenarios.append(self.scenario_of(pt))
                parse(self.scenarios[-1], f'{self.name}-p{i:04d}.yaml')
            except (ScenarioError, ValueError) as e:
                where = ', '.join(f'{a["label"]}={_short(v)}' for a, v in zip(self.axes, pt))
                raise SpecError(f'{name}: point {i} ({where}) rejected by the scenario schema: '
                                f'{e}') from None

    def _axes(self, axes):
        if not isinstance(axes, list):
            raise ValueError('axes: expected a list of {key, values} (or {key, range})')
        out = []
        for j, a in enumerate(axes):
            if not isinstance(a, dict) or 'key' not in a:
                raise ValueError(f'axes[{j}]: expected a mapping with key and values/range')
            for k in a:
                if k not in AXIS_KEYS:
                    raise ValueError(f'axes[{j}].{k}: unknown key (allowed: key, values, '
                                     'range, label, names)')
            keys = a['key'] if isinstance(a['key'], list) else [a['key']]
            if not keys or not all(isinstance(k, str) for k in keys):
                raise ValueError(f'axes[{j}].key: expected a scenario key or a list of them')
            for k in keys:
                parse_key(k)
            label = str(a.get('label', keys[0]))
            if ('values' in a) == ('range' in a):
                raise ValueError(f'axes[{j}] ({label}): give exactly one of values, range')
            if 'values' in a:
                vals = a['values']
                if not isinstance(vals, list) or not vals:
                    raise ValueError(f'axes[{j}] ({label}): values: empty axis')
                names = a.get('names')
                if names is not None and (not isinstance(names, list) or len(names) != len(vals)
                                          or len(set(map(str, names))) != len(names)):
                    raise ValueError(f'axes[{j}] ({label}): names: one distinct name per value')
                out.append({'keys': keys, 'label': label, 'values': vals,
                            'names': [str(n) for n in names] if names else None})
            else:
                r = a['range']
                if (self.sampling != 'random' or not isinstance(r, list) or len(r) != 2
                        or not all(isinstance(x, (int, float)) for x in r) or not r[0] < r[1]):
                    raise ValueError(f'axes[{j}] ({label}): range: [low, high] with low < high, '
                                     'for random sampling only')
                out.append({'keys': keys, 'label': label, 'range': [float(x) for x in r]})
        labels = [a['label'] for a in out]
        if len(set(labels)) != len(labels):
            raise ValueError('axes: two axes with the same label (give each a label)')
        return out

    def _points(self):
        if self.sampling == 'grid':
            return [list(p) for p in itertools.product(*[a['values'] for a in self.axes])]
        rng = np.random.default_rng(self.seed)
        if all('values' in a for a in self.axes):
            # discrete axes: distinct conditions (a repeated one would count twice in the
            # report's shares and narrow their confidence intervals for nothing)
            sizes = [len(a['values']) for a in self.axes]
            n = math.prod(sizes)
            if self.samples > n:
                raise ValueError(f'campaign.samples: {self.samples} distinct conditions asked, '
                                 f'the axes have {n}')
            pts = []
            for flat in sorted(rng.choice(n, size=self.samples, replace=False).tolist()):
                pt = []
                for a, size in zip(reversed(self.axes), reversed(sizes)):
                    flat, j = divmod(flat, size)
                    pt.append(copy.deepcopy(a['values'][j]))
                pts.append(pt[::-1])
            return pts
        pts = []
        for _ in range(self.samples):
            pt = []
            for a in self.axes:
                if 'range' in a:
                    pt.append(float(rng.uniform(*a['range'])))
                else:
                    pt.append(copy.deepcopy(a['values'][int(rng.integers(len(a['values'])))]))
            pts.append(pt)
        return pts

    @staticmethod
    def value_name(axis, v):
        """How a value of `axis` is shown (table, report): its name, or the value itself."""
        if axis.get('names'):
            return axis['names'][axis['values'].index(v)]
        return json.dumps(v) if isinstance(v, (list, dict)) else v

    def scenario_of(self, point) -> dict:
        data = copy.deepcopy(self.base)
        for a, v in zip(self.axes, point):
            for k in a['keys']:
                set_key(data, k, v)
        return data

    def tasks(self):
        """Every run of the campaign: (key, point index, variant dict), twins first."""
        out = []
        for i in range(len(self.points)):
            if self.twin:
                for o in self.observers:
                    out.append(self._task(i, o, False, True))
            for o in self.observers:
                for f in self.ftc:
                    out.append(self._task(i, o, f, False))
        return out

    def _task(self, i, observer, ftc, twin):
        variant = {'observer': observer, 'ftc': ftc, 'twin': twin}
        blob = json.dumps([self.scenarios[i], variant], sort_keys=True, default=str)
        key = f'p{i:04d}-{observer}-{"twin" if twin else ("ftc" if ftc else "noftc")}-' \
              + hashlib.sha1(blob.encode()).hexdigest()[:10]
        return {'key': key, 'point': i, 'scenario': self.scenarios[i], **variant}


def _short(v) -> str:
    s = json.dumps(v, default=str)
    return s if len(s) <= 40 else s[:37] + '...'


def without_faults(data: dict) -> dict:
    """The fault-free twin of a scenario: the same noise (same seed), no other sensor fault, no
    dynamics fault."""
    twin = copy.deepcopy(data)
    faults = twin.get('faults') or {}
    faults['sensor'] = [f for f in (faults.get('sensor') or []) if f.get('type') == 'noise']
    faults['dynamics'] = []
    twin['faults'] = faults
    return twin


# ---------------------------------------------------------------------------------------------
# One run (a Dask task): simulator -> report metrics, never raises
# ---------------------------------------------------------------------------------------------
def _run_with_bag(task, scn, out_dir: str):
    """Simulate with the run's bag written to out_dir/bags/<key>.mcap; the run dict read from
    the payloads in memory (no second read of the file)."""
    from imftc_common import contract as C
    from imftc_common.bag import BagWriter
    from imftc_common.steps import StepWriter
    from imftc_bringup import report as R
    from imftc_bringup.sim import simulate
    payloads = {t.name: [] for t in C.ALL_TOPICS}
    appenders = [payloads[t.name].append for t in C.ALL_TOPICS]
    bags = pathlib.Path(out_dir) / 'bags'
    bags.mkdir(parents=True, exist_ok=True)
    with BagWriter(str(bags / f"{task['key']}.mcap"), overwrite=True) as writer:
        sw = StepWriter(writer, scn.run.Ts_ns, scenario=scn)

        def sink(k, step):
            for add, p in zip(appenders, step):
                add(p)
            sw.add_step(k, step)
        simulate(scn, task['observer'], task['ftc'], sink=sink)
    return R.load_run(f"{task['key']}.mcap", label=task['key'], payloads=payloads)


def run_task(task, out_dir: str, keep_bags: bool = False, twin_omega=None):
    """Run one task; returns its row (status ok | diverged | rejected | error)."""
    from imftc_bringup.scenario import ScenarioError, parse
    from imftc_bringup import report as R
    from imftc_bringup.sim import record
    t0 = time.perf_counter()
    row = {'key': task['key'], 'point': task['point'], 'observer': task['observer'],
           'ftc': task['ftc'], 'twin': task['twin'], 'status': 'ok', 'message': ''}
    try:
        data = without_faults(task['scenario']) if task['twin'] else task['scenario']
        scn = parse(data, f"{task['key']}.yaml")
    except ScenarioError as e:
        row.update(status='rejected', message=str(e))
        return _finish(row, t0)
    try:
        with np.errstate(all='ignore'):
            if keep_bags:
                run = _run_with_bag(task, scn, out_dir)
            else:   # the values as the bag would give them, without encoding and decoding
                from imftc_bringup.reporting.decode import run_from_values
                run = run_from_values(record(scn, task['observer'], task['ftc']),
                                      task['observer'], label=task['key'])
        onset = None if task['twin'] else R.fault_onset(run)
        twin = None
        if twin_omega is not None:   # the twin's speed on the same sample grid
            twin = {'t': run['t'][:len(twin_omega)], 'omega': twin_omega,
                    'meta': {'label': f"twin of {task['key']}"}}
        m = R.compute_metrics(run, onset, twin=twin)
        for k, v in m.items():
            if k not in ('label', 'observer', 'ftc'):
                row[k] = v
        row['ftc_seen'] = m['ftc']
        if task['twin']:
            np.save(_twin_path(out_dir, task), run['omega'])
        if m['diverged_at'] is not None:
            row.update(status='diverged', message=f"left physical bounds at t = "
                                                  f"{m['diverged_at']:.3f} s")
    except Exception as e:   # a simulator or metric failure is a row, never a lost campaign
        row.update(status='error', message=f'{type(e).__name__}: {e}'.splitlines()[0])
    return _finish(row, t0)


def _finish(row, t0):
    row['wall_s'] = time.perf_counter() - t0
    for k, v in list(row.items()):   # JSON/Parquet-friendly scalars
        if isinstance(v, (np.floating, np.integer)):
            row[k] = v.item()
        if isinstance(row[k], float) and not math.isfinite(row[k]):
            row[k] = None if math.isnan(row[k]) else row[k]
    return row


def _twin_path(out_dir, task):
    return pathlib.Path(out_dir) / 'twins' / f"p{task['point']:04d}-{task['observer']}.npy"


def _save_row(out_dir, row):
    runs = pathlib.Path(out_dir) / 'runs'
    tmp = runs / f".{row['key']}.tmp"
    tmp.write_text(json.dumps(row, sort_keys=True, default=str))
    os.replace(tmp, runs / f"{row['key']}.json")   # atomic: a kill leaves no half row


def _task_with_twin(task, out_dir, keep_bags, _twin_row=None):
    """Dask entry: the faulty run, after its twin (a dependency), with the twin's speed."""
    twin = None
    if _twin_row is not None:
        p = _twin_path(out_dir, task)
        if p.is_file():
            twin = np.load(p)
    row = run_task(task, out_dir, keep_bags, twin)
    _save_row(out_dir, row)
    return row


# ---------------------------------------------------------------------------------------------
# The campaign
# ---------------------------------------------------------------------------------------------
def connect(scheduler, workers: int):
    """A Dask client: the given scheduler (one-line error if it does not answer) or an
    embedded LocalCluster of `workers` single-threaded processes."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout='5s'), None
        except (OSError, TimeoutError) as e:
            raise SpecError(f'--scheduler {scheduler}: no Dask scheduler answers there '
                            f'({type(e).__name__})') from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


def run_campaign(spec: Spec, out_dir, workers=None, scheduler=None, keep_bags=False,
                 progress=None):
    """Run every task not yet done in `out_dir`; write results.parquet; return the table."""
    out = pathlib.Path(out_dir)
    (out / 'runs').mkdir(parents=True, exist_ok=True)
    (out / 'twins').mkdir(parents=True, exist_ok=True)
    (out / 'scenarios').mkdir(parents=True, exist_ok=True)
    import yaml
    for i, data in enumerate(spec.scenarios):   # each point as a scenario file (reruns)
        f = out / 'scenarios' / f'p{i:04d}.yaml'
        if not f.exists():
            f.write_text(yaml.safe_dump(data, sort_keys=False))
    tasks = spec.tasks()
    done = {p.stem for p in (out / 'runs').glob('*.json')}
    todo = [t for t in tasks if t['key'] not in done]
    n_total, n_skip = len(tasks), len(tasks) - len(todo)
    if progress:
        progress(n_skip, n_total, 0, None)
    if todo:
        client, cluster = connect(scheduler, workers or os.cpu_count() or 1)
        try:
            from distributed import as_completed
            futures, twins = [], {}
            for t in todo:
                if t['twin']:
                    f = client.submit(_task_with_twin, t, str(out), keep_bags, pure=False,
                                      key=t['key'])
                    twins[(t['point'], t['observer'])] = f
                    futures.append(f)
            for t in todo:
                if t['twin']:
                    continue
                dep = twins.get((t['point'], t['observer']))
                if dep is None and spec.twin:   # twin finished in an earlier (killed) run
                    dep = True
                futures.append(client.submit(_task_with_twin, t, str(out), keep_bags, dep,
                                             pure=False, key=t['key']))
            failed = 0
            t0 = time.monotonic()
            for i, f in enumerate(as_completed(futures), 1):
                row = f.result()
                failed += row['status'] != 'ok'
                if progress:
                    el = time.monotonic() - t0
                    eta = el / i * (len(todo) - i)
                    progress(n_skip + i, n_total, failed, eta)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return write_table(spec, out)


def write_table(spec: Spec, out: pathlib.Path):
    """results.parquet from the per-run files: one row per run, axis values as columns,
    sorted by point and variant (the same table whatever the order of completion)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    rows = []
    for t in spec.tasks():
        f = out / 'runs' / f"{t['key']}.json"
        if not f.is_file():
            continue
        row = json.loads(f.read_text())
        for a, v in zip(spec.axes, spec.points[t['point']]):
            row[f"axis:{a['label']}"] = spec.value_name(a, v)
        rows.append(row)
    cols = sorted({k for r in rows for k in r})
    first = ['key', 'point'] + [c for c in cols if c.startswith('axis:')] + \
            ['observer', 'ftc', 'twin', 'status', 'message']
    cols = [c for c in first if c in cols] + [c for c in cols if c not in first]
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    pq.write_table(table, out / 'results.parquet')
    return table


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog='campaign.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--spec', required=True)
    ap.add_argument('--out', required=True)
    ap.add_argument('--workers', type=int, default=None)
    ap.add_argument('--scheduler', default=None)
    ap.add_argument('--keep-bags', action='store_true')
    ap.add_argument('--no-report', action='store_true')
    a = ap.parse_args(argv)
    if a.workers is not None and a.workers < 1:
        print(f'campaign: --workers: expected >= 1, got {a.workers}', file=sys.stderr)
        return 2
    try:
        spec = Spec(a.spec)
    except SpecError as e:
        print(f'campaign: {e}', file=sys.stderr)
        return 2
    from imftc_common.progress import Progress
    bar = {}

    def progress(done, total, failed, eta):
        # the shared display: one updating line on a terminal, a line per 10 % elsewhere
        if 'p' not in bar:
            bar['p'] = Progress(total, f'campaign {spec.name}', unit='runs')
        bar['p'].note = f'{failed} failed'
        bar['p'].update_to(done)
    t0 = time.monotonic()
    try:
        table = run_campaign(spec, a.out, a.workers, a.scheduler, a.keep_bags, progress)
    except SpecError as e:
        print(f'campaign: {e}', file=sys.stderr)
        return 2
    finally:
        if 'p' in bar:
            bar['p'].close()
    status = table.column('status').to_pylist() if table.num_rows else []
    print(f'campaign {spec.name}: {table.num_rows} runs ({status.count("ok")} ok) in '
          f'{time.monotonic() - t0:.0f} s -> {pathlib.Path(a.out) / "results.parquet"}',
          file=sys.stderr)
    if not a.no_report:
        from imftc_bringup.campaign_report import write_campaign_report
        md = write_campaign_report(spec, table, pathlib.Path(a.out) / 'report')
        print(md)
    return 0


if __name__ == '__main__':
    sys.exit(main())
