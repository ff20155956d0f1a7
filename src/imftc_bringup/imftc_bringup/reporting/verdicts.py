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


def observer_order(names):
    """The observers of the runs, each once: those of the contract (C.OBSERVER_NAMES, its
    order) first, then any other name as it first appears ('lo->ekf' after a swap, a new
    observer read from a bag's frame_id)."""
    seen = list(dict.fromkeys(names))
    known = [o for o in C.OBSERVER_NAMES if o in seen]
    return known + [o for o in seen if o not in known]


def _pair_verdict(out, setting, oa, ra, ob, rb):
    """Observer oa's run ra against observer ob's run rb (same FTC setting): one entry per
    compared metric in out['pairs'] (keys named by the observers) and one sentence."""
    wins = {oa: 0, ob: 0}
    parts = []
    n_cmp = 0
    for key, name, unit in COMPARED:
        a, b = _rank_value(ra, key), _rank_value(rb, key)
        if a is None or b is None or (math.isinf(a) and math.isinf(b)):
            continue
        n_cmp += 1
        if a == b or (math.isfinite(a) and math.isfinite(b)
                      and abs(a - b) <= TIE_REL * max(abs(a), abs(b))):
            better = None
        else:
            better = ob if b < a else oa
            wins[better] += 1
        out['pairs'].append({'setting': setting, 'metric': key, oa: a, ob: b, 'better': better,
                             f'{oa}_label': ra['label'], f'{ob}_label': rb['label']})
        if better is None:
            parts.append(f'{name}: equal within {TIE_REL:.0%} ({_fmt(a, unit)} vs '
                         f'{_fmt(b, unit)})')
        else:
            bv, wv = (b, a) if better == ob else (a, b)
            parts.append(f'{name}: {better.upper()} ({_fmt(bv, unit)} vs {_fmt(wv, unit)}, '
                         f'{_ratio_text(bv, wv)})')
    if n_cmp:
        n = wins[oa] + wins[ob]
        lead = (ob.upper() if wins[ob] > wins[oa] else oa.upper() if wins[oa] > wins[ob]
                else 'neither observer')
        out['text'].append(
            f'With {setting} ({ra["label"]} vs {rb["label"]}): {lead} is better overall, '
            f'{ob.upper()} wins {wins[ob]} and {oa.upper()} wins {wins[oa]} of {n_cmp} '
            f'compared metrics ({n_cmp - n} ties within {TIE_REL:.0%}). '
            + '; '.join(parts) + '.')


def _ftc_effect(out, obs, on, off):
    """One sentence: observer obs with FTC (run on) against without (run off)."""
    parts = []
    for key in ('speed_track_rmse_post', 'speed_est_rmse_post', 'max_track_err_post'):
        a, b = _rank_value(on, key), _rank_value(off, key)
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
        out['text'].append(f'FTC effect on {obs.upper()} ({off["label"]} -> '
                           f'{on["label"]}): ' + '; '.join(parts) + '.')


def compare(metrics):
    """Per compared metric: the best run and the others' ratio to it; for each FTC setting,
    the verdicts of every observer against every other (each run of one against each run of
    the other: any number of runs and observers, names from the bags' estimate frame_ids);
    for each observer with runs with and without FTC, the FTC effect.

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
    # observer pairs: same FTC setting, every run of observer A against every run of B
    groups = {}
    for m in metrics:
        groups.setdefault(m['ftc'], {}).setdefault(m['observer'], []).append(m)
    observers = observer_order(m['observer'] for m in metrics)
    for ftc, by_obs in groups.items():
        setting = {True: 'FTC on', False: 'FTC off', None: 'FTC unknown'}[ftc]
        present = [o for o in observers if o in by_obs]
        for i, oa in enumerate(present):
            for ob in present[i + 1:]:
                for ra in by_obs[oa]:
                    for rb in by_obs[ob]:
                        _pair_verdict(out, setting, oa, ra, ob, rb)
    # FTC benefit: same observer, FTC on vs off
    for obs in observers:
        for on_run in groups.get(True, {}).get(obs, []):
            for off_run in groups.get(False, {}).get(obs, []):
                _ftc_effect(out, obs, on_run, off_run)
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
