"""Report, comparison of runs: the best run per metric, observer-against-observer verdicts
for every pair of observers with the same FTC setting, and the FTC effect per observer; the
sentences of report.md. Not in the paper (which compares LO and EKF from its figures)."""
from __future__ import annotations

import math

from imftc_common import contract as C

TIE_REL = 0.02          # observer comparison: values within 2 % of each other are a tie


# (key, short name, unit) of the metrics that are compared (lower is better)
COMPARED = (
    ('speed_track_rmse_pre', 'speed-tracking RMSE before the fault', 'rad/s'),
    ('speed_track_rmse_post', 'speed-tracking RMSE after the fault', 'rad/s'),
    ('speed_track_rmse_param', 'speed-tracking RMSE during the Rs/Rr change', 'rad/s'),
    ('speed_est_rmse_pre', 'speed-estimation RMSE before the fault', 'rad/s'),
    ('speed_est_rmse_post', 'speed-estimation RMSE after the fault', 'rad/s'),
    ('speed_est_rmse_param', 'speed-estimation RMSE during the Rs/Rr change', 'rad/s'),
    ('flux_est_rmse_pre', 'flux-estimation RMSE before the fault', 'Wb'),
    ('flux_est_rmse_post', 'flux-estimation RMSE after the fault', 'Wb'),
    ('flux_track_rmse_post', 'flux-tracking RMSE after the fault', 'Wb'),
    ('detection_delay', 'fault-detection delay', 's'),
    ('recon_rel_error', 'relative fault-reconstruction error', ''),
    ('recovery_time', 'speed recovery time', 's'),
    ('max_track_err_post', 'max speed-tracking error after the fault', 'rad/s'),
)


def _rank_value(m, key):
    """Value used for ranking: missing-as-failure (never detected / not recovered /
    non-finite) -> +inf; not applicable -> None."""
    v = m.get(key)
    if key == 'detection_delay' and v is None:
        return None if (m.get('fault_time') is None or m.get('false_alarm')) else math.inf
    if key == 'recovery_time' and v is None:
        return math.inf if m.get('max_track_err_post') is not None else None
    if v is None:
        return None
    return v if math.isfinite(v) else math.inf


def _fmt(v, unit=''):
    if v is None:
        return 'n/a'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, float) and not math.isfinite(v):
        return 'NaN' if math.isnan(v) else 'inf'
    if isinstance(v, float):
        a = abs(v)
        s = f'{v:.3g}' if (a >= 1e4 or (a < 1e-3 and a != 0)) else f'{v:.4g}'
        return s + (f' {unit}' if unit else '')
    return str(v)


def _ratio_text(better, worse):
    if not math.isfinite(worse):
        return 'the other fails / diverges'
    if better == 0:
        return 'the better one is exactly 0' if worse > 0 else 'equal'
    return f'{worse / better:.2f}x'


def compare(metrics):
    """Per compared metric: the best run and the others' ratio to it; and, for each FTC
    setting that has both an LO and an EKF run, the observer-vs-observer verdicts.

    Returns {'per_metric': [...], 'pairs': [...], 'text': [sentences]}.  Computed from the
    numbers only (lower is better for every compared metric, see :data:`COMPARED`).
    """
    out = {'per_metric': [], 'pairs': [], 'text': []}
    for key, name, unit in COMPARED:
        vals = [(m['label'], _rank_value(m, key)) for m in metrics]
        vals = [(lab, v) for lab, v in vals if v is not None]
        if len(vals) < 2:
            continue
        best_label, best = min(vals, key=lambda x: x[1])
        if not math.isfinite(best):
            continue
        others = [dict(label=lab, value=v, ratio=(v / best if best > 0 else
                                                  (math.inf if v > 0 else 1.0)))
                  for lab, v in vals if lab != best_label]
        out['per_metric'].append(dict(metric=key, best_label=best_label, best_value=best,
                                      others=others))
    # observer pairs: same FTC setting, one LO run and one EKF run
    groups = {}
    for m in metrics:
        groups.setdefault(m['ftc'], {}).setdefault(m['observer'], []).append(m)
    for ftc, by_obs in groups.items():
        if len(by_obs.get('lo', [])) != 1 or len(by_obs.get('ekf', [])) != 1:
            continue
        lo, ekf = by_obs['lo'][0], by_obs['ekf'][0]
        setting = {True: 'FTC on', False: 'FTC off', None: 'FTC unknown'}[ftc]
        wins = {'lo': 0, 'ekf': 0}
        parts = []
        for key, name, unit in COMPARED:
            a, b = _rank_value(lo, key), _rank_value(ekf, key)
            if a is None or b is None or (math.isinf(a) and math.isinf(b)):
                continue
            if a == b or (math.isfinite(a) and math.isfinite(b)
                          and abs(a - b) <= TIE_REL * max(abs(a), abs(b))):
                better = None
            else:
                better = 'ekf' if b < a else 'lo'
                wins[better] += 1
            out['pairs'].append(dict(setting=setting, metric=key, lo=a, ekf=b, better=better,
                                     lo_label=lo['label'], ekf_label=ekf['label']))
            if better is None:
                parts.append(f'{name}: equal within {TIE_REL:.0%} ({_fmt(a, unit)} vs '
                             f'{_fmt(b, unit)})')
            else:
                bv, wv = (b, a) if better == 'ekf' else (a, b)
                parts.append(f'{name}: {better.upper()} ({_fmt(bv, unit)} vs {_fmt(wv, unit)}, '
                             f'{_ratio_text(bv, wv)})')
        n = wins['lo'] + wins['ekf']
        n_cmp = sum(1 for q in out['pairs'] if q['setting'] == setting)
        if n_cmp:
            lead = ('EKF' if wins['ekf'] > wins['lo'] else 'LO' if wins['lo'] > wins['ekf']
                    else 'neither observer')
            out['text'].append(
                f'With {setting} ({lo["label"]} vs {ekf["label"]}): {lead} is better overall, '
                f'EKF wins {wins["ekf"]} and LO wins {wins["lo"]} of {n_cmp} compared metrics '
                f'({n_cmp - n} ties within {TIE_REL:.0%}). '
                + '; '.join(parts) + '.')
    # FTC benefit: same observer, FTC on vs off
    for obs in C.OBSERVER_NAMES:
        on = groups.get(True, {}).get(obs, [])
        off = groups.get(False, {}).get(obs, [])
        if len(on) == 1 and len(off) == 1:
            parts = []
            for key in ('speed_track_rmse_post', 'speed_est_rmse_post', 'max_track_err_post'):
                a, b = _rank_value(on[0], key), _rank_value(off[0], key)
                if a is None or b is None:
                    continue
                name = dict((k, n) for k, n, _ in COMPARED)[key]
                if not math.isfinite(a) and not math.isfinite(b):
                    parts.append(f'{name}: both diverge')
                elif not math.isfinite(a):
                    parts.append(f'{name} {_fmt(b)} without FTC, diverges with FTC')
                elif not math.isfinite(b):
                    parts.append(f'{name} diverges without FTC, {_fmt(a)} with FTC')
                elif a <= b:
                    parts.append(f'{name} {_fmt(b)} -> {_fmt(a)} ({_ratio_text(a, b)} lower '
                                 f'with FTC)')
                else:
                    parts.append(f'{name} {_fmt(b)} -> {_fmt(a)} (FTC makes it worse, '
                                 f'{_ratio_text(b, a)})')
            if parts:
                out['text'].append(f'FTC effect on {obs.upper()} ({off[0]["label"]} -> '
                                   f'{on[0]["label"]}): ' + '; '.join(parts) + '.')
    for m in metrics:
        if m.get('diverged_at') is not None:
            out['text'].append(f'Run {m["label"]} diverges at t = {m["diverged_at"]:.4f} s '
                               f'(non-finite or out-of-bounds state/estimate); its metrics '
                               f'after that time are not meaningful.')
        if m.get('false_alarm'):
            out['text'].append(f'Run {m["label"]} raises a false alarm at t = '
                               f'{m["false_alarm_time"]:.4f} s.')
    if not out['pairs']:
        for pm in out['per_metric']:
            name, unit = next((n, u) for k, n, u in COMPARED if k == pm['metric'])
            rest = ', '.join(f'{o["label"]} {_fmt(o["value"], unit)} '
                             f'({_ratio_text(pm["best_value"], o["value"])})'
                             for o in pm['others'])
            out['text'].append(f'Best {name}: {pm["best_label"]} '
                               f'({_fmt(pm["best_value"], unit)}); {rest}.')
    return out
