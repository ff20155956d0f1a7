"""The campaign report: who wins where, with bootstrap confidence intervals (report.md + figures).

* Per metric (lower is better), the share of conditions in which EKF-FTC beats LO-FTC, with a
  95 % bootstrap confidence interval over the campaign's points (B = 2000 resamples of the
  points, percentile interval, fixed seed: the same table gives the same report). A tie counts
  one half.
* The FTC effect per observer: the share of points where FTC lowers the fault-induced speed
  deviation (and the post-fault tracking RMSE), and the median ratio FTC-on / FTC-off, with CIs.
* Where each variant fails: diverged (left physical bounds), false alarm (detection before the
  fault, or in the fault-free twin), missed detection (a fault, never detected), drawn against
  the first two axes.
* The worst cases, each with the one command that reruns it as a single scenario.
"""
from __future__ import annotations

import json
import math
import pathlib

import numpy as np

B = 2000
CI_SEED = 20261215

METRICS = (
    ('fault_dev_rmse', 'fault-induced speed deviation RMS(omega - omega_twin) after onset', 'rad/s'),
    ('speed_track_rmse_post', 'speed-tracking RMSE after the fault', 'rad/s'),
    ('speed_est_rmse_post', 'speed-estimation RMSE after the fault', 'rad/s'),
    ('speed_est_rmse_pre', 'speed-estimation RMSE before the fault', 'rad/s'),
    ('flux_est_rmse_post', 'flux-estimation RMSE after the fault', 'Wb'),
    ('flux_track_rmse_post', 'flux-tracking RMSE after the fault', 'Wb'),
    ('detection_delay', 'fault-detection delay', 's'),
    ('recon_rel_error', 'relative fault-reconstruction error', ''),
)


def _num(v):
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def bootstrap_share(wins, rng, n=B):
    """Mean of `wins` (1, 0.5, 0) with a 95 % percentile bootstrap interval."""
    w = np.asarray(wins, float)
    if len(w) == 0:
        return None, None, None
    idx = rng.integers(0, len(w), size=(n, len(w)))
    means = w[idx].mean(axis=1)
    return float(w.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def bootstrap_median(x, rng, n=B):
    x = np.asarray(x, float)
    if len(x) == 0:
        return None, None, None
    idx = rng.integers(0, len(x), size=(n, len(x)))
    med = np.median(x[idx], axis=1)
    return float(np.median(x)), float(np.percentile(med, 2.5)), float(np.percentile(med, 97.5))


def _by_variant(rows):
    out = {}
    for r in rows:
        out[(r['point'], r['observer'], 'twin' if r['twin'] else bool(r['ftc']))] = r
    return out


def failures(row):
    """The failure kinds of one run."""
    kinds = []
    if row['status'] in ('diverged',):
        kinds.append('diverged')
    if row['status'] in ('error', 'rejected'):
        kinds.append(row['status'])
    if row.get('false_alarm'):
        kinds.append('false alarm')
    # report.py leaves the delay unset after a false alarm: that run is not also a miss
    if not row['twin'] and row.get('fault_time') is not None and row['status'] == 'ok' \
            and row.get('detection_delay') is None and not row.get('false_alarm'):
        kinds.append('missed detection')
    return kinds


def rerun_command(out_dir, row) -> str:
    scn = pathlib.Path(out_dir).parent / 'scenarios' / f"p{row['point']:04d}.yaml"
    ftc = '' if row['ftc'] else ' --no-ftc'
    return (f"scripts/sim.sh --scenario {scn} --observer {row['observer']}{ftc} "
            f"--out p{row['point']:04d}-{row['observer']}.mcap")


def _fmt(v, unit=''):
    if v is None:
        return 'n/a'
    return f'{v:.3g}{(" " + unit) if unit else ""}'


def write_campaign_report(spec, table, out_dir) -> str:
    """Write report.md and figures into out_dir; returns the path of report.md."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = table.to_pylist()
    rng = np.random.default_rng(CI_SEED)
    idx = _by_variant(rows)
    points = sorted({r['point'] for r in rows})
    L = ['# Campaign ' + spec.name, '',
         f'{len(points)} conditions ({spec.sampling}: ' + ', '.join(a['label'] for a in spec.axes)
         + f'), base scenario `{spec.base_path.name}`, observers {", ".join(spec.observers)}, '
         f'FTC {"/".join("on" if f else "off" for f in spec.ftc)}'
         + (', fault-free twin per observer' if spec.twin else '') + f'; {len(rows)} runs.', '']
    status = {}
    for r in rows:
        status[r['status']] = status.get(r['status'], 0) + 1
    L += ['Runs by status: ' + ', '.join(f'{k} {v}' for k, v in sorted(status.items())), '']
    # -- EKF-FTC vs LO-FTC ------------------------------------------------------------------
    if {'lo', 'ekf'} <= set(spec.observers) and True in spec.ftc:
        L += ['## EKF-FTC against LO-FTC', '',
              'Share of conditions where EKF-FTC is better (lower), 95 % bootstrap CI over the '
              'conditions; n = conditions where both runs have the metric.', '',
              '| metric | EKF-FTC better in | 95 % CI | n | median LO-FTC | median EKF-FTC |',
              '|---|---|---|---|---|---|']
        for key, name, unit in METRICS:
            wins, lo_v, ekf_v = [], [], []
            for p in points:
                a, b = idx.get((p, 'lo', True)), idx.get((p, 'ekf', True))
                if a is None or b is None or not (_num(a.get(key)) and _num(b.get(key))):
                    continue
                lo_v.append(a[key])
                ekf_v.append(b[key])
                wins.append(1.0 if b[key] < a[key] else 0.5 if b[key] == a[key] else 0.0)
            share, lo, hi = bootstrap_share(wins, rng)
            if share is None:
                L.append(f'| {name} | n/a | | 0 | | |')
                continue
            L.append(f'| {name} | {100 * share:.0f} % | {100 * lo:.0f}-{100 * hi:.0f} % | '
                     f'{len(wins)} | {_fmt(float(np.median(lo_v)), unit)} | '
                     f'{_fmt(float(np.median(ekf_v)), unit)} |')
        L.append('')
    # -- FTC effect ---------------------------------------------------------------------------
    if set(spec.ftc) == {True, False}:
        L += ['## Effect of FTC per observer', '',
              'Share of conditions where FTC on is better than off, and the median ratio '
              'on/off (< 1: FTC helps), 95 % bootstrap CIs.', '',
              '| observer | metric | FTC better in | 95 % CI | median on/off | 95 % CI | n |',
              '|---|---|---|---|---|---|---|']
        for o in spec.observers:
            for key in ('fault_dev_rmse', 'speed_track_rmse_post'):
                wins, ratio = [], []
                for p in points:
                    on, off = idx.get((p, o, True)), idx.get((p, o, False))
                    if on is None or off is None or not (_num(on.get(key)) and _num(off.get(key))):
                        continue
                    wins.append(1.0 if on[key] < off[key] else 0.5 if on[key] == off[key] else 0.0)
                    if off[key] > 0:
                        ratio.append(on[key] / off[key])
                s, slo, shi = bootstrap_share(wins, rng)
                m, mlo, mhi = bootstrap_median(ratio, rng)
                if s is None:
                    continue
                L.append(f'| {o} | {key} | {100 * s:.0f} % | {100 * slo:.0f}-{100 * shi:.0f} % | '
                         f'{_fmt(m)} | {_fmt(mlo)}-{_fmt(mhi)} | {len(wins)} |')
        L.append('')
    # -- failures ---------------------------------------------------------------------------
    L += ['## Where each variant fails', '', '| variant | diverged | false alarm | missed detection '
          '| error/rejected | of |', '|---|---|---|---|---|---|']
    variants = [(o, v) for o in spec.observers for v in (['twin'] if spec.twin else [])
                + list(spec.ftc)]
    for o, v in variants:
        rs = [idx[(p, o, v)] for p in points if (p, o, v) in idx]
        kinds = [failures(r) for r in rs]
        cnt = {k: sum(k in ks for ks in kinds) for k in ('diverged', 'false alarm',
                                                           'missed detection')}
        bad = sum(('error' in ks) or ('rejected' in ks) for ks in kinds)
        L.append(f'| {_variant_name(o, v)} | {cnt["diverged"]} | {cnt["false alarm"]} | '
                 f'{cnt["missed detection"]} | {bad} | {len(rs)} |')
    L.append('')
    fig = _failure_figure(spec, idx, points, variants, out)
    if fig:
        L += [f'![failures against the axes]({fig})', '']
    # -- worst cases --------------------------------------------------------------------------
    L += ['## Worst cases', '', 'Largest fault-induced deviation (or a failure) per variant; each '
          'line reruns that condition alone.', '']
    for o, v in variants:
        if v == 'twin':
            continue
        rs = [idx[(p, o, v)] for p in points if (p, o, v) in idx]
        rs.sort(key=lambda r: (r['status'] == 'ok',
                               -(r.get('fault_dev_rmse') or r.get('speed_track_rmse_post') or 0)))
        for r in rs[:3]:
            what = ', '.join(failures(r)) or f"deviation {_fmt(r.get('fault_dev_rmse'), 'rad/s')}"
            axes = ', '.join(f'{a["label"]} = {_short(spec.value_name(a, val))}'
                             for a, val in zip(spec.axes, spec.points[r['point']]))
            L.append(f'* {_variant_name(o, v)}, point {r["point"]} ({axes}): {what}  ')
            L.append(f'  `{rerun_command(out, r)}`')
    L.append('')
    md = out / 'report.md'
    md.write_text('\n'.join(L))
    return str(md)


def _short(v):
    s = json.dumps(v)
    return s if len(s) <= 30 else s[:27] + '...'


def _variant_name(o, v):
    name = o.upper()
    return f'{name} fault-free twin' if v == 'twin' else f'{name}-FTC' if v else f'{name} (FTC off)'


def _axis_values(spec, j, points):
    axis = spec.axes[j]
    vals = [spec.value_name(axis, spec.points[p][j]) for p in points]
    if all(isinstance(v, (int, float)) for v in vals):
        return np.asarray(vals, float), None
    labels = sorted({str(v) for v in vals})
    return np.asarray([labels.index(str(v)) for v in vals], float), labels


def _failure_figure(spec, idx, points, variants, out):
    if not spec.axes or not points:
        return None
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    x, xl = _axis_values(spec, 0, points)
    if len(spec.axes) > 1:
        y, yl = _axis_values(spec, 1, points)
    else:
        y, yl = np.zeros(len(points)), None
    n = len(variants)
    fig, axs = plt.subplots(1, n, figsize=(3.2 * n, 3.2), squeeze=False, sharey=True)
    style = {'ok': ('tab:green', 'o'), 'diverged': ('tab:red', 'x'),
             'false alarm': ('tab:orange', '^'), 'missed detection': ('tab:purple', 'v'),
             'error': ('black', 's'), 'rejected': ('gray', 's')}
    rng = np.random.default_rng(0)
    jit = 0.02 * (np.ptp(x) or 1.0)
    for ax, (o, v) in zip(axs[0], variants):
        for k, p in enumerate(points):
            r = idx.get((p, o, v))
            if r is None:
                continue
            kinds = failures(r) or ['ok']
            c, m = style[kinds[0]]
            ax.scatter(x[k] + rng.uniform(-jit, jit), y[k], c=c, marker=m, s=22)
        ax.set_title(_variant_name(o, v), fontsize=9)
        ax.set_xlabel(spec.axes[0]['label'], fontsize=8)
        if xl:
            ax.set_xticks(range(len(xl)), [s[:12] for s in xl], rotation=45, fontsize=6)
        if yl:
            ax.set_yticks(range(len(yl)), [s[:12] for s in yl], fontsize=6)
    if len(spec.axes) > 1:
        axs[0][0].set_ylabel(spec.axes[1]['label'], fontsize=8)
    handles = [plt.Line2D([], [], color=c, marker=m, ls='') for c, m in style.values()]
    fig.legend(handles, list(style), loc='lower center', ncol=6, fontsize=7)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    name = 'fig_failures.png'
    fig.savefig(out / name, dpi=90)
    plt.close(fig)
    return name
