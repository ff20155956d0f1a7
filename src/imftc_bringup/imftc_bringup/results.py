"""Generator of docs/results.md: the paper comparison (LO vs EKF, FTC on/off) and the Ts/2 check.

Not in the paper: the paper compares LO-FTC and EKF-FTC from its figures; this module turns the
section 6 scenario into numbers and acceptance checks.

    scripts/results.sh [--out docs/results.md] [--workers 2] [--keep-bags DIR]

What it runs (in-process monolithic simulator, :func:`imftc_bringup.sim.simulate`, recorded
to a temporary MCAP through the contract codec and :class:`StepWriter`, exactly as ``sim.sh``
does, then measured with :func:`imftc_bringup.report.load_run` / ``compute_metrics``):

* ros_ws/scenarios/paper.yaml and paper_dynamics_fault.yaml x every registered observer x {FTC
  on, off}, each measured against a fault-free twin (the same scenario without its fault, same
  seed, one per scenario and observer): ``fault_dev_rmse`` = RMS(omega - omega_twin) after
  onset and its FTC on/off cut (report.fault_deviation).
* the Ts-halving check: paper.yaml with Ts = 100 us instead of 200 us (every observer x FTC on/off),
  with every per-step parameter rescaled so that the continuous-time design is unchanged
  (:func:`halved_ts_scenario`), and each metric's relative change against the Ts = 200 us run.

The runs are spread over a multiprocessing pool (2 workers by default).

Fault time: the metrics use the fault onset of the scenario file (the ``start`` of its
harmonic sensor fault / dynamics fault), not the onset estimated from the recorded truth, so the
detection delay is measured from the true onset.

Steady-state speed-estimation error (not a report metric): RMS(omega_hat - omega) over the
plateaus of the reference profile (consecutive reference points with the same non-zero speed),
each from 0.5 s after the plateau starts (ramp smoothing 0.1 s plus the speed loop's
transient) to its end, whole run (the fault and the Rs/Rr change included), in % of
mean(|omega_ref|) over the same samples (the report's ``speed_est_pct`` convention).
"""
from __future__ import annotations

import argparse
import copy
import math
import multiprocessing
import os
import pathlib
import shlex
import sys
import tempfile
import time

import numpy as np

from imftc_common import contract as C

ROOT = pathlib.Path(os.environ.get('IMFTC_ROOT') or
                    pathlib.Path(__file__).resolve().parents[3])
SCENARIO_DIR = ROOT / 'ros_ws' / 'scenarios'
MAIN_SCENARIOS = ('paper.yaml', 'paper_dynamics_fault.yaml')
# every registered observer (imftc_observers.registry, names via the package metadata)
OBSERVERS = C.OBSERVER_NAMES
PLATEAU_SETTLE = 0.5     # s after a reference plateau starts (see module docstring)

# acceptance thresholds (issue)
ACC_SS_PCT = 2.0         # steady-state speed-estimation RMSE < 2 % of the reference
ACC_FTC_REDUCTION = 0.5  # FTC reduces the 12-20 s tracking RMSE by >= 50 %
ACC_DETECTION = 0.050    # s

# Ts-halving: metrics compared, with the absolute floor of the tolerance max(5 %, floor).
# Floors (our choice, the issue gives 0.01 rad/s for speeds): the same ~1e-4 of the signal scale
# for the other units (0.01 rad/s of ~100 rad/s): 1e-4 Wb of 0.8 Wb, 0.01 percentage points;
# the detection time is quantised by the coarse Ts: one sample (200 us); the reconstruction
# error (dimensionless) 0.005.
REL_TOL = 0.05
TS_METRICS = (
    ('speed_track_rmse_pre', 'speed-tracking RMSE, 0.5-12 s', 'rad/s', 0.01),
    ('speed_track_rmse_post', 'speed-tracking RMSE, 12-20 s', 'rad/s', 0.01),
    ('speed_track_rmse_param', 'speed-tracking RMSE, 14-16 s (Rs/Rr +50 %)', 'rad/s', 0.01),
    ('speed_est_rmse_pre', 'speed-estimation RMSE, 0.5-12 s', 'rad/s', 0.01),
    ('speed_est_rmse_post', 'speed-estimation RMSE, 12-20 s', 'rad/s', 0.01),
    ('flux_est_rmse_pre', 'flux-estimation RMSE, 0.5-12 s', 'Wb', 1e-4),
    ('flux_est_rmse_post', 'flux-estimation RMSE, 12-20 s', 'Wb', 1e-4),
    ('ss_speed_est_pct', 'steady-state speed-estimation RMSE', '%', 0.01),
    ('detection_delay', 'detection delay', 's', 2e-4),
    ('recon_rel_error', 'relative reconstruction error', '', 0.005),
)


# ---------------------------------------------------------------------------------------------
# Scenarios
# ---------------------------------------------------------------------------------------------
def fault_start(scn):
    """Onset of the scenario's (first) harmonic sensor fault or dynamics fault [s]; None."""
    starts = [f.start for f in scn.sensor_faults if f.type != 'noise']
    starts += [f.start for f in scn.dynamics_faults]
    return min(starts) if starts else None


def halved_ts_scenario(scn, noise_density: bool = True):
    """The raw mapping of `scn` with Ts halved and the per-step parameters rescaled.

    Not in the paper. Which parameters are per step (docstrings of ekf.EKFParams, ftc.FTCParams):

    * EKF ``q`` and ``q_r`` (per-step process-noise covariances of a continuous white noise Q_c):
      q_d = Q_c Ts, so they are halved. EKF ``r`` (per-sample measurement variance) is the sensor variance.
    * FTC exosystem estimator: its gain depends on q/r only; its continuous bandwidth is
      ~sqrt(q/r)/Ts (small-gain steady-state Kalman filter), so the same design needs
      q/r x 1/4: q x 1/2 (per-step process noise, as above) and r x 2 (a per-sample noise
      variance of a fixed noise density, next point).
    * Sensor noise: the check is a discretisation check of ONE continuous-time problem, so the
      current-sensor noise keeps its spectral density sigma^2 Ts: std x sqrt(2), and the EKF's r
      (= sensor variance) x 2. With ``noise_density=False`` the sensor keeps its per-sample std
      instead (a faster ADC of the same sensor: half the noise density), EKF r unchanged and the
      FTC q x 1/4 with r unchanged (same bandwidth).
    * ``ftc.n_confirm`` (consecutive samples above the threshold) x 2: the same 1 ms.
    * Continuous-time already (unchanged): LO k, Kp, Ki (the observer multiplies by Ts itself),
      the MRAS's omega_b, omega_c,
      IOLC lambda_phi, lambda_w, the FTC threshold [A], fault frequencies and amplitudes, the
      reference, the vehicle, the motor. ``n_sub`` (RK4 sub-steps per period) stays 2: the
      plant step h = Ts/2 halves too.
    """
    raw = copy.deepcopy(scn.raw)
    Ts = scn.run.Ts / 2.0
    raw['scenario'] = dict(raw['scenario'], Ts=Ts, name=scn.run.name + '_ts_half')
    obs = dict(raw.get('observers') or {})
    ekf = dict(obs.get('ekf') or {})
    r_factor = 2.0 if noise_density else 1.0
    ekf['q'] = [0.5 * v for v in scn.observers['ekf'].q]
    if scn.observers['ekf'].q_r > 0:         # kappa's random walk, per step as q
        ekf['q_r'] = 0.5 * scn.observers['ekf'].q_r
    ekf['r'] = [r_factor * v for v in scn.observers['ekf'].r]
    ekf.setdefault('p0', list(scn.observers['ekf'].p0))
    ekf.setdefault('p_reset', list(scn.observers['ekf'].p_reset))
    obs['ekf'] = ekf
    raw['observers'] = obs
    ftc = dict(raw.get('ftc') or {})
    if noise_density:
        ftc['q'] = 0.5 * scn.ftc.q
        ftc['r'] = 2.0 * scn.ftc.r
    else:
        ftc['q'] = 0.25 * scn.ftc.q
        ftc['r'] = scn.ftc.r
    ftc['n_confirm'] = 2 * scn.ftc.n_confirm
    raw['ftc'] = ftc
    if noise_density:
        faults = copy.deepcopy(raw.get('faults') or {})
        for f in faults.get('sensor') or []:
            if f.get('type') == 'noise':
                f['std'] = f['std'] * math.sqrt(2.0)
        raw['faults'] = faults
    return raw


def _plain(obj):
    """Tuples -> lists recursively (yaml.safe_dump)."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def write_scenario(raw, path):
    import yaml
    from imftc_bringup.scenario import load
    path = pathlib.Path(path)
    path.write_text('# generated by imftc_bringup.results (Ts-halving check, fault-free twin)\n'
                    + yaml.safe_dump(_plain(raw), sort_keys=False))
    return load(path)


# ---------------------------------------------------------------------------------------------
# One run (worker)
# ---------------------------------------------------------------------------------------------
def plateau_mask(scn, t):
    pts = scn.reference.points
    mask = np.zeros(len(t), bool)
    for (t0, w0), (t1, w1) in zip(pts[:-1], pts[1:]):
        if w0 == w1 and w0 != 0:
            end = t1 if (t1, w1) != pts[-1] else math.inf
            mask |= (t >= t0 + PLATEAU_SETTLE) & (t < end)
    if pts[-1][1] != 0:
        mask |= t >= pts[-1][0] + PLATEAU_SETTLE
    return mask


def run_one(job):
    """Simulate, record, measure one run. job = dict(key, scenario, observer, ftc, tmp)."""
    from imftc_bringup.report import compute_metrics, load_run
    from imftc_bringup.sim import simulate
    from imftc_common.bag import BagWriter
    from imftc_bringup.scenario import load
    from imftc_common.steps import StepWriter
    t0 = time.perf_counter()
    c0 = time.process_time()
    scn = load(job['scenario'])
    bag = os.path.join(job['tmp'], f"{job['key']}.mcap")
    with BagWriter(bag, overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)
        n = simulate(scn, job['observer'], job['ftc'], sink=sw.add_step)
    t_sim = time.perf_counter() - t0
    run = load_run(bag, job['key'])
    if not job.get('keep'):
        os.remove(bag)
    tf = fault_start(scn)
    twin = load_run(job['twin'], 'twin') if job.get('twin') else None
    m = compute_metrics(run, tf, twin=twin)
    with np.errstate(all='ignore'):
        pm = plateau_mask(scn, run['t'])
        e = run['omega_hat'][pm] - run['omega'][pm]
        ref = float(np.mean(np.abs(run['omega_ref'][pm]))) if pm.any() else 0.0
        m['ss_speed_est_rmse'] = float(np.sqrt(np.mean(e * e))) if pm.any() else None
        m['ss_speed_est_pct'] = (100.0 * m['ss_speed_est_rmse'] / ref
                                 if m['ss_speed_est_rmse'] is not None and ref > 0 else None)
        finite = all(np.all(np.isfinite(run[k])) for k in
                     ('omega', 'omega_hat', 'phi', 'phi_hat', 'i_s_alpha', 'i_s_beta'))
    m['all_finite'] = bool(finite)
    m['t_end'] = float(run['t'][-1])
    m.update(key=job['key'], scenario=scn.run.name, observer_cfg=job['observer'],
             ftc_enabled=job['ftc'], Ts=scn.run.Ts, n_steps=n, wall_sim=t_sim,
             wall=time.perf_counter() - t0, cpu=time.process_time() - c0)
    return m


# ---------------------------------------------------------------------------------------------
# Formatting
# ---------------------------------------------------------------------------------------------
def fmt(v, unit='', digits=4):
    if v is None:
        return 'n/a'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, float) and not math.isfinite(v):
        return 'NaN' if math.isnan(v) else 'inf'
    if isinstance(v, (int, float)):
        a = abs(v)
        s = f'{v:.{digits - 1}e}' if (a != 0 and (a < 1e-3 or a >= 1e5)) else f'{v:.{digits}g}'
        return s + (f' {unit}' if unit else '')
    return str(v)


def run_label(m):
    return f"{m['observer_cfg'].upper()}, FTC {'on' if m['ftc_enabled'] else 'off'}"


METRIC_ROWS = (
    ('speed_track_rmse_pre', 'speed-tracking RMSE before the fault (0.5-12 s)', 'rad/s'),
    ('speed_track_rmse_post', 'speed-tracking RMSE after the fault (12-20 s)', 'rad/s'),
    ('speed_track_rmse_param', 'speed-tracking RMSE during Rs/Rr +50 % (14-16 s)', 'rad/s'),
    ('speed_est_rmse_pre', 'speed-estimation RMSE before the fault', 'rad/s'),
    ('speed_est_rmse_post', 'speed-estimation RMSE after the fault', 'rad/s'),
    ('speed_est_rmse_param', 'speed-estimation RMSE during Rs/Rr +50 %', 'rad/s'),
    ('flux_est_rmse_pre', 'flux-estimation RMSE before the fault', 'Wb'),
    ('flux_est_rmse_post', 'flux-estimation RMSE after the fault', 'Wb'),
    ('ss_speed_est_pct', 'steady-state speed-estimation RMSE (plateaus, % of ref)', '%'),
    ('detection_delay', 'detection delay', 's'),
    ('false_alarm', 'false alarm before the fault', ''),
    ('recon_rel_error', 'relative fault-reconstruction error', ''),
    ('max_track_err_post', 'max speed-tracking error after the fault', 'rad/s'),
    ('fault_dev_rmse', 'fault-induced speed deviation RMS(omega - omega_twin) after the fault',
     'rad/s'),
    ('fault_dev_max', 'max fault-induced speed deviation', 'rad/s'),
    ('recovered', 'recovered (true speed and flux, and estimates)', ''),
    ('flux_true_dev_max', 'max true-flux deviation abs(phi/phi_ref - 1) after 0.5 s', ''),
    ('diverged_est_at', 'estimates diverged at', 's'),
    ('diverged_true_at', 'true states diverged at', 's'),
    ('diverged_at', 'diverged at', 's'),
)


def ftc_reduction(results, scenario, observer):
    on = results.get((scenario, observer, True))
    off = results.get((scenario, observer, False))
    if not on or not off:
        return None
    a, b = on['speed_track_rmse_post'], off['speed_track_rmse_post']
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
        return None
    return 1.0 - a / b


def deviation_cut(results, scenario, observer):
    """1 - fault_dev_rmse(FTC on) / fault_dev_rmse(FTC off), both against the twin."""
    on = results.get((scenario, observer, True))
    off = results.get((scenario, observer, False))
    if not on or not off:
        return None
    a, b = on.get('fault_dev_rmse'), off.get('fault_dev_rmse')
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
        return None
    return 1.0 - a / b


def acceptance(m, reduction):
    """[(check, PASS/FAIL/—, value text)] of one run."""
    out = []
    stable = m['diverged_at'] is None and m['all_finite']
    out.append(('stable 0-20 s', stable, 'stable' if stable else
                f"diverged at {fmt(m['diverged_at'], 's')}"))
    v = m['ss_speed_est_pct']
    out.append((f'steady-state speed-est. < {ACC_SS_PCT:g} %',
                v is not None and math.isfinite(v) and v < ACC_SS_PCT, fmt(v, '%', 3)))
    if m['ftc_enabled']:
        out.append((f'FTC reduces 12-20 s tracking RMSE >= {ACC_FTC_REDUCTION:.0%}',
                    reduction is not None and reduction >= ACC_FTC_REDUCTION,
                    'n/a' if reduction is None else f'{100 * reduction:.1f} %'))
    else:
        out.append((f'FTC reduces 12-20 s tracking RMSE >= {ACC_FTC_REDUCTION:.0%}', None,
                    'baseline'))
    d = m['detection_delay']
    out.append((f'detection within {1000 * ACC_DETECTION:g} ms',
                d is not None and d <= ACC_DETECTION,
                'never' if d is None else f'{1000 * d:.1f} ms'))
    out.append(('no false alarm', not m['false_alarm'],
                'none' if not m['false_alarm'] else f"at {fmt(m['false_alarm_time'], 's')}"))
    return out


def _pf(ok):
    return '—' if ok is None else ('PASS' if ok else '**FAIL**')


def ts_check(base, half, key, floor):
    a, b = base.get(key), half.get(key)
    if a is None and b is None:
        return None, None, None
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
        return None, None, False
    rel = (b - a) / a if a != 0 else (math.inf if b != a else 0.0)
    ok = abs(b - a) <= max(REL_TOL * abs(a), floor)
    return rel, b - a, ok


def write_doc(path, cmd, results, ts_results, wall, workers):
    allruns = list(results.values()) + [m for v in ts_results.values() for m in v.values()]
    cpu = sum(m['cpu'] for m in allruns)
    L = []
    w = L.append
    w('# Results: LO vs EKF, FTC on/off, and the Ts-halving check')
    w('')
    w('Generated by `' + cmd + '` (module `imftc_bringup.results`, '
      f'{len(results) + sum(len(v) for v in ts_results.values())} runs on {workers} worker '
      f'processes, {wall:.0f} s wall time, {cpu:.0f} s CPU time in the workers; the wall time '
      'grows when other jobs share the cores). Do not edit by hand: re-run the command.')
    w('')
    w('Each run is the in-process monolithic simulator (`imftc_bringup.sim.simulate`: the same '
      'stage objects as the graph nodes, in lockstep order) recorded to MCAP through the topic '
      'contract and measured with `imftc_bringup.report.load_run` / `compute_metrics` '
      '(definitions in the `report.py` module docstring). The fault time is the scenario\'s '
      'fault onset (12 s). "Steady-state speed-estimation RMSE" is RMS(omega_hat - omega) over '
      'the reference plateaus (100 rad/s 3.5-6 s, 140 rad/s 7.5-9 s, 80 rad/s 11-20 s; each '
      f'from {PLATEAU_SETTLE:g} s after the plateau start, fault and Rs/Rr change included) in % '
      'of the mean reference over those samples. The acceptance checks are the issue\'s; '
      'they are required of the FTC-on runs; the FTC-off runs are the baseline and their '
      'checks are shown for information.')
    w('')
    fails = []
    for scen in [s[:-5] for s in MAIN_SCENARIOS]:
        keys = [(scen, o, f) for o in OBSERVERS for f in (True, False)]
        runs = [results[k] for k in keys if k in results]
        if not runs:
            continue
        fc = runs[0]['fault_class']
        w(f'## {scen}.yaml ({fc} fault at {fmt(runs[0]["fault_time"], "s")})')
        w('')
        w('| metric | ' + ' | '.join(run_label(m) for m in runs) + ' |')
        w('|---|' + '---:|' * len(runs))
        for key, name, unit in METRIC_ROWS:
            w(f'| {name} | ' + ' | '.join(fmt(m.get(key), unit) for m in runs) + ' |')
        red = {o: ftc_reduction(results, scen, o) for o in OBSERVERS}
        w('| FTC on/off reduction of the 12-20 s tracking RMSE | ' + ' | '.join(
            ('n/a' if red[m['observer_cfg']] is None else
             f"{100 * red[m['observer_cfg']]:.1f} %") if m['ftc_enabled'] else '—'
            for m in runs) + ' |')
        cut = {o: deviation_cut(results, scen, o) for o in OBSERVERS}
        w('| FTC on/off cut of the fault-induced deviation (vs the fault-free twin) | '
          + ' | '.join(('n/a' if cut[m['observer_cfg']] is None else
                        f"{100 * cut[m['observer_cfg']]:.1f} %") if m['ftc_enabled'] else '—'
                       for m in runs) + ' |')
        w('')
        w('Acceptance checks:')
        w('')
        checks = {run_label(m): acceptance(m, red[m['observer_cfg']]) for m in runs}
        names = [c[0] for c in next(iter(checks.values()))]
        w('| run | ' + ' | '.join(names) + ' |')
        w('|---|' + '---|' * len(names))
        for m in runs:
            row = checks[run_label(m)]
            w(f'| {run_label(m)} | ' + ' | '.join(f'{_pf(ok)} ({txt})' for _, ok, txt in row)
              + ' |')
            for cname, ok, txt in row:
                if ok is False and m['ftc_enabled']:
                    fails.append(f'{scen}.yaml, {run_label(m)}: {cname}: {txt}')
        w('')
    # --- Ts-halving ---------------------------------------------------------------------
    w('## Ts-halving check (paper.yaml, Ts = 200 us -> 100 us)')
    w('')
    w('Target (issue): every metric changes by less than 5 % or by less than an absolute floor, '
      'whichever is larger. Floors (the issue gives 0.01 rad/s; the others are ours, the same '
      '~1e-4 of the signal scale): 0.01 rad/s, 1e-4 Wb, 0.01 percentage points, one coarse '
      'sample (0.2 ms) for the detection delay, 0.005 for the dimensionless reconstruction '
      'error.')
    w('')
    w('Scaling of the per-step parameters (`results.halved_ts_scenario`), so that the '
      'continuous-time design is the same:')
    w('')
    w('* EKF `q`, `q_r` x 1/2 (per-step covariance of a continuous process noise, q_d = Q_c Ts); '
      'EKF `r` = sensor variance (see noise below).')
    w('* FTC exosystem estimator: its gain depends on q/r and its bandwidth is ~sqrt(q/r)/Ts, so '
      'q/r x 1/4 keeps it (q x 1/2 and r x 2, or q x 1/4 with the per-sample noise unchanged).')
    w('* `ftc.n_confirm` 5 -> 10 samples (the same 1 ms).')
    w('* Unchanged (continuous-time parameters or handled inside the code): LO k, Kp, Ki; IOLC '
      'lambdas; FTC threshold; the fault, reference, vehicle and motor; `n_sub` = 2 (the plant '
      'RK4 step halves with Ts).')
    w('* Current-sensor noise, two variants: **(A) same noise density** (the discretisation check '
      'proper: ONE continuous-time problem, sigma^2 Ts kept): noise std x sqrt(2), EKF r x 2, FTC '
      'q x 1/2, r x 2. **(B) same per-sample noise** (the same sensor sampled twice as fast: half '
      'the noise density): noise std and EKF r unchanged, FTC q x 1/4. Variant A is the one the '
      'target applies to; B shows which metrics are noise-dominated. The noise realisation '
      'differs from the Ts = 200 us run in both (other sample count, same seed).')
    w('')
    for variant, title in (('A', '(A) same noise density'), ('B', '(B) same per-sample noise')):
        half = ts_results.get(variant)
        if not half:
            continue
        w(f'### {title}')
        w('')
        cols = [(o, f) for o in OBSERVERS for f in (True, False)]
        w('| metric | ' + ' | '.join(
            f"{o.upper()} FTC {'on' if f else 'off'}: 200 us / 100 us / change" for o, f in cols)
          + ' |')
        w('|---|' + '---|' * len(cols))
        n_fail = 0
        for key, name, unit, floor in TS_METRICS:
            cells = []
            for o, f in cols:
                b = results.get(('paper', o, f))
                h = half.get((o, f))
                if b is None or h is None:
                    cells.append('n/a')
                    continue
                rel, diff, ok = ts_check(b, h, key, floor)
                if ok is None:
                    cells.append(f'{fmt(b.get(key), unit)} / {fmt(h.get(key), unit)}')
                    continue
                rtxt = 'n/a' if rel is None else (f'{100 * rel:+.1f} %' if math.isfinite(rel)
                                                  else 'inf')
                cells.append(f'{fmt(b.get(key), unit)} / {fmt(h.get(key), unit)} / {rtxt} '
                             f'{_pf(ok)}')
                if ok is False:
                    n_fail += 1
                    if variant == 'A':
                        fails.append(f'Ts-halving (A), {o.upper()} FTC {"on" if f else "off"}: '
                                     f'{name}: {fmt(b.get(key), unit)} -> '
                                     f'{fmt(h.get(key), unit)} ({rtxt})')
            w(f'| {name} | ' + ' | '.join(cells) + ' |')
        w('')
        w(f'{n_fail} metric/run pairs outside the target in variant {variant}.')
        w('')
    if ts_results:
        w('Reading the two variants (independent of the numbers above): the noise model is part '
          'of the comparison. The LO passes the current noise to omega_hat through the static '
          'gain Kp (luenberger.py: Kp eps_k, per sample), so its noise-driven speed error scales '
          'with the per-sample noise std (larger in A by sqrt(2)), while the EKF\'s scales with '
          'the noise density (the same in A, halved in B). A metric that moves in one variant '
          'and not in the other is noise-dominated; one that moves in both is a genuine '
          'Ts dependence of the closed loop (discretisation of the observer / FTC / IOLC).')
        w('')
    w('## Failures')
    w('')
    if fails:
        w('The following required checks FAIL (FTC-on acceptance and Ts-halving variant A):')
        w('')
        for s in fails:
            w(f'* {s}')
    else:
        w('None: every FTC-on acceptance check and every variant-A Ts-halving comparison passes.')
    w('')
    w('## Run times')
    w('')
    w('| run | Ts | steps | wall [s] | CPU [s] |')
    w('|---|---:|---:|---:|---:|')
    for m in allruns:
        w(f"| {m['key']} | {m['Ts'] * 1e6:g} us | {m['n_steps']} | {m['wall']:.1f} | "
          f"{m['cpu']:.1f} |")
    w('')
    pathlib.Path(path).write_text('\n'.join(L))
    return fails


ISSUE8_RUNS = (
    ['--cases', 'mismatch', '--seeds', '1'],
    ['--cases', 'phase', '--seeds', '1', '--duration', '14'],
    ['--cases', 'tones', '--seeds', '1,2,3,4,5'],
)


def append_issue8(path, workers):
    """Append the issue 8 tables (robustness.py) to the results document."""
    from imftc_bringup import robustness
    parts = ['', '# Issue 8: FTC without an oracle', '',
             'Module `imftc_bringup.robustness` (cases, definitions and thresholds in its '
             'docstring; figures of each faulty run against a fault-free twin run with the '
             'same seed). Commands: ' + '; '.join(
                 '`scripts/robustness.sh ' + ' '.join(r) + '`' for r in ISSUE8_RUNS) + '.', '']
    with tempfile.TemporaryDirectory(prefix='imftc_issue8_') as tmp:
        for i, r in enumerate(ISSUE8_RUNS):
            out = os.path.join(tmp, f'{i}.md')
            robustness.main(r + ['--workers', str(workers), '--out', out])
            text = pathlib.Path(out).read_text().splitlines()
            parts += ['## ' + text[0].lstrip('# ')] + [ln.replace('## ', '### ', 1)
                                                       if ln.startswith('## ') else ln
                                                       for ln in text[1:]]
            with open(path, 'a') as f:      # each case as soon as it is done
                f.write('\n'.join(parts) + '\n')
            parts = []


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='results.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default=str(ROOT / 'docs' / 'results.md'))
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--no-ts-check', action='store_true', help='skip the Ts-halving runs')
    ap.add_argument('--keep-bags', default=None, help='keep the MCAP bags in this directory')
    ap.add_argument('--issue8', action='store_true',
                    help='append the issue 8 evaluation (imftc_bringup.robustness): Rs/Rr '
                         'mismatch and phase-sensor faults (14 s runs) on seed 1, unknown tones '
                         'over seeds 1-5')
    a = ap.parse_args(argv)
    from imftc_bringup.scenario import ScenarioError, load
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix='imftc_results_') as tmp:
        bags = a.keep_bags or tmp
        os.makedirs(bags, exist_ok=True)
        jobs = []
        twins = []
        try:
            for s in MAIN_SCENARIOS:
                # fault-free twin, same seed (report.fault_deviation): one per observer
                tw_yaml = os.path.join(bags, f'{s[:-5]}_twin.yaml')
                from imftc_bringup.robustness import without_faults
                write_scenario(without_faults(load(SCENARIO_DIR / s).raw), tw_yaml)
                for o in OBSERVERS:
                    tw = dict(key=f'{s[:-5]}_{o}_twin', scenario=tw_yaml, observer=o, ftc=True,
                              tmp=bags, keep=True, group='twin')
                    twins.append(tw)
                    for f in (True, False):
                        jobs.append(dict(key=f"{s[:-5]}_{o}_{'ftc' if f else 'noftc'}",
                                         scenario=str(SCENARIO_DIR / s), observer=o, ftc=f,
                                         tmp=bags, keep=bool(a.keep_bags), group=None,
                                         twin=os.path.join(bags, f"{tw['key']}.mcap")))
            if not a.no_ts_check:
                base = load(SCENARIO_DIR / 'paper.yaml')
                for variant, dens in (('A', True), ('B', False)):
                    p = os.path.join(bags, f'paper_ts_half_{variant}.yaml')
                    write_scenario(halved_ts_scenario(base, dens), p)
                    for o in OBSERVERS:
                        for f in (True, False):
                            jobs.insert(0, dict(
                                key=f"paper_ts_half_{variant}_{o}_{'ftc' if f else 'noftc'}",
                                scenario=p, observer=o, ftc=f, tmp=bags,
                                keep=bool(a.keep_bags), group=(variant, o, f)))
        except ScenarioError as e:
            print(f'results: {e}', file=sys.stderr)
            return 2
        ctx = multiprocessing.get_context('fork')
        with ctx.Pool(max(1, a.workers)) as pool:
            out = []
            for m in pool.imap_unordered(run_one, twins):
                print(f"results: {m['key']}: {m['n_steps']} steps in {m['wall']:.1f} s",
                      file=sys.stderr, flush=True)
                out.append(m)
            for m in pool.imap_unordered(run_one, jobs):
                print(f"results: {m['key']}: {m['n_steps']} steps in {m['wall']:.1f} s",
                      file=sys.stderr, flush=True)
                out.append(m)
    by_key = {j['key']: j for j in jobs + twins}
    results, ts_results = {}, {}
    for m in out:
        g = by_key[m['key']]['group']
        if g == 'twin':
            continue
        if g is None:
            results[(m['scenario'], m['observer_cfg'], m['ftc_enabled'])] = m
        else:
            ts_results.setdefault(g[0], {})[(g[1], g[2])] = m
    wall = time.perf_counter() - t0
    cmd = 'scripts/results.sh' + (' ' + ' '.join(shlex.quote(x) for x in argv)
                                  if argv else '')
    fails = write_doc(a.out, cmd, results, ts_results, wall, a.workers)
    if a.issue8:
        append_issue8(a.out, a.workers)
    print(f'results: wrote {a.out} in {wall:.0f} s; {len(fails)} failed checks', file=sys.stderr)
    for s in fails:
        print(f'results: FAIL {s}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
