"""Report, output files: report.md (tables and comparison), metrics.csv, metrics.json."""
from __future__ import annotations

import csv
import json
import math
import os

from imftc_bringup.reporting.metrics import ONSET_K_SIGMA, RECON_SKIP, T_SETTLE
from imftc_bringup.reporting.verdicts import _fmt


TABLES = (
    ('Speed tracking (omega_ref - omega)', (
        ('speed_track_rmse_pre', 'RMSE pre-fault [rad/s]'),
        ('speed_track_rmse_post', 'RMSE post-fault [rad/s]'),
        ('speed_track_rmse_param', 'RMSE Rs/Rr change [rad/s]'),
        ('max_track_err_post', 'max post-fault [rad/s]'),
        ('recovery_time', 'recovery time [s]'))),
    ('Speed estimation (omega_hat - omega)', (
        ('speed_est_rmse_pre', 'RMSE pre [rad/s]'), ('speed_est_pct_pre', 'pre [%]'),
        ('speed_est_rmse_post', 'RMSE post [rad/s]'), ('speed_est_pct_post', 'post [%]'),
        ('speed_est_rmse_param', 'RMSE Rs/Rr [rad/s]'), ('speed_est_pct_param', 'Rs/Rr [%]'))),
    ('Rotor flux (|phi_hat| - |phi|, phi_ref - |phi|)', (
        ('flux_est_rmse_pre', 'est. RMSE pre [Wb]'), ('flux_est_rmse_post', 'est. RMSE post [Wb]'),
        ('flux_est_rmse_param', 'est. RMSE Rs/Rr [Wb]'),
        ('flux_track_rmse_pre', 'track RMSE pre [Wb]'),
        ('flux_track_rmse_post', 'track RMSE post [Wb]'),
        ('flux_track_rmse_param', 'track RMSE Rs/Rr [Wb]'))),
    ('Fault detection and reconstruction', (
        ('fault_time', 'T_f [s]'), ('detection_delay', 'detection delay [s]'),
        ('false_alarm', 'false alarm'), ('false_alarm_time', 'false alarm at [s]'),
        ('recon_rel_error', 'reconstruction error [-]'),
        ('fault_dev_rmse', 'fault-induced deviation RMS [rad/s]'),
        ('recovered', 'recovered (true + est.)'))),
    ('Divergence (estimates and true states)', (
        ('diverged_est_at', 'estimates diverged at [s]'),
        ('diverged_true_at', 'true states diverged at [s]'),
        ('flux_true_dev_max', 'max |phi/phi_ref - 1| [-]'))),
)


def _cell(m, key):
    v = m.get(key)
    if key == 'detection_delay' and v is None:
        if m.get('false_alarm'):
            return 'n/a (alarm before fault)'
        return 'none' if m.get('fault_time') is not None else 'n/a'
    if key == 'recovery_time' and v is None and m.get('max_track_err_post') is not None:
        return 'not recovered'
    if key in ('diverged_at', 'diverged_est_at', 'diverged_true_at') and v is None:
        return 'no'
    if key == 'detection_delay' and v is not None:
        return f'{v * 1e3:.1f} ms'
    return _fmt(v)


def _json_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return 'NaN' if math.isnan(v) else ('Infinity' if v > 0 else '-Infinity')
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    return v


def write_report(out_dir, runs, metrics, comparison, figures, threshold=None):
    """Write report.md, metrics.csv and metrics.json into out_dir."""
    keys = list(metrics[0].keys())
    with open(os.path.join(out_dir, 'metrics.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(keys)
        for m in metrics:
            w.writerow(['' if m.get(k) is None else m.get(k) for k in keys])
    doc = dict(metrics=metrics, comparison=comparison,
               runs=[dict(r['meta'], n_steps=len(r['t'])) for r in runs],
               definitions=dict(t_settle=T_SETTLE, recon_skip=RECON_SKIP,
                                onset_k_sigma=ONSET_K_SIGMA, threshold=threshold,
                                doc='see imftc_bringup/report.py module docstring'),
               figures=figures)
    with open(os.path.join(out_dir, 'metrics.json'), 'w') as f:
        json.dump(_json_value(doc), f, indent=1)
    L = ['# IM drive comparison report', '']
    L.append('| run | bag | observer | FTC | fault class | steps | duration [s] |')
    L.append('|---|---|---|---|---|---|---|')
    for r, m in zip(runs, metrics):
        meta = r['meta']
        ftc = {True: 'on', False: 'off', None: 'unknown (never detected)'}[meta['ftc']]
        L.append(f'| {meta["label"]} | `{os.path.basename(meta["path"])}` | {meta["observer"]} '
                 f'| {ftc} | {meta["fault_class"]} | {len(r["t"])} | {m["duration"]:.3f} |')
    ft = sorted({m['fault_time'] for m in metrics}, key=lambda x: (x is None, x))
    L += ['', f'Fault onset T_f: {", ".join(_fmt(x, "s") for x in ft)}; metric windows: pre = '
          f'[t0 + {T_SETTLE} s, T_f), post = [T_f, end], Rs/Rr = samples with Rs above its '
          f'nominal value. Definitions: module docstring of `imftc_bringup/report.py`.', '']
    for title, cols in TABLES:
        L.append(f'## {title}')
        L.append('')
        L.append('| run | ' + ' | '.join(c for _, c in cols) + ' |')
        L.append('|---|' + '---|' * len(cols))
        for m in metrics:
            L.append(f'| {m["label"]} | ' + ' | '.join(_cell(m, k) for k, _ in cols) + ' |')
        L.append('')
    L.append('## Comparison')
    L.append('')
    L += [s + '\n' for s in comparison['text']] or ['(a single run: nothing to compare)\n']
    notes = [(r['meta']['label'], n) for r in runs for n in r['meta']['notes']]
    if notes:
        L.append('## Notes')
        L += [f'* {lab}: {n}' for lab, n in notes]
        L.append('')
    L.append('## Figures')
    L.append('')
    for fig in figures:
        L.append(f'![{fig}]({fig})')
    L.append('')
    with open(os.path.join(out_dir, 'report.md'), 'w') as f:
        f.write('\n'.join(L))
