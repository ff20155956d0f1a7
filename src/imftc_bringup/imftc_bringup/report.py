"""Comparison report of recorded runs: metrics table and figures (paper section 6, Figs. 2-5).

Not in the paper as code: the paper compares LO-FTC and EKF-FTC qualitatively from its
Figures 2-5 (reference/real/estimated speed and rotor flux, current and EV velocity, each with a
zoom around the fault at t = 12 s).  This module reads any number of MCAP bags written by the
graph's recorder or by the monolithic simulator (identical format, imftc_common.contract) and
turns that comparison into numbers and overlaid figures:

    report.sh BAG... --out DIR [--fault-time T] [--labels L...] [--threshold A] [--twins BAG...]

writes ``DIR/report.md`` (metrics tables + a generated comparison paragraph),
``DIR/metrics.csv``, ``DIR/metrics.json`` and ``fig_speed.png``, ``fig_flux.png``,
``fig_currents.png``, ``fig_ev.png``, ``fig_ftc.png``.  A missing bag, a non-MCAP file, a bag
without a needed topic or a payload that breaks the contract layout -> one line on stderr and
exit code 2.  Runs that diverge (NaN/inf or absurd values) are reported, never a crash.

Re-usable API (tests, docs): :func:`load_run`, :func:`fault_onset`, :func:`compute_metrics`,
:func:`compare`, :func:`make_figures`, :func:`write_report`.

Metric definitions (all RMS values are sqrt(mean(e^2)) over the samples of the window):

* Windows: ``pre``  = [t0 + T_SETTLE, T_f) with T_SETTLE = 0.5 s (flux build-up of the paper
  scenario: 0.3 s, plus margin; t0 = first sample);  ``post`` = [T_f, t_end];  ``param`` = the
  samples where /motor/state Rs is above its first (nominal) value (paper: Rs, Rr +50 %,
  14-16 s).  A window without samples gives ``None`` ("n/a").
* ``speed_track_rmse_<w>``: RMS(omega_ref - omega) [rad/s] (omega = true mechanical speed).
* ``speed_est_rmse_<w>``: RMS(omega_hat - omega) [rad/s]; ``speed_est_pct_<w>``: the same in %
  of mean(|omega_ref|) over the window.
* ``flux_est_rmse_<w>``: RMS(|phi_hat_r| - |phi_r|) [Wb];  ``flux_track_rmse_<w>``:
  RMS(phi_ref - |phi_r|) [Wb] (true flux modulus against its reference).
* ``detection_delay``: first t >= T_f with detected = 1, minus T_f [s]; None ("none") if never.
  ``false_alarm``: detected = 1 at some t < T_f (then ``false_alarm_time`` is the first such t
  and the delay is None, because the flag is latched).
* ``recon_rel_error``: sensor faults: RMS(f_hat - e_true) / RMS(e_true) over [T_f + 0.2 s,
  t_end], alpha and beta together (e_true = /fault/truth e_alpha/e_beta, which include the
  sensor noise: the noise RMS over the fault RMS is the floor of this number, ~3 % in the paper
  scenario).  Dynamics faults (f_s1/f_s2 of /fault/truth not all zero): d_next (the estimate the
  FTC applies over the next period, compared with f_s of the same step) or, when d_next is zero
  throughout (FTC off), f_hat.
* ``recovery_time``: over [T_f, T_rec_end) with T_rec_end = start of the Rs change when that
  comes after T_f, else t_end: the time after T_f from which |omega_ref - omega| stays below
  max(1 % |omega_ref|, 0.5 rad/s) up to T_rec_end; 0 if it never leaves the band; None ("not
  recovered") if the last sample of the window is outside the band.
* ``max_track_err_post``: max |omega_ref - omega| over [T_f, t_end] [rad/s].
* ``diverged_est_at``: first t where an estimate is non-finite, |omega_hat - omega| >
  max(0.5 max|omega_ref|, 50) rad/s or |phi_hat| > 5 max(phi_ref); ``diverged_true_at``: first t
  where a TRUE state is non-finite, |omega_ref - omega| exceeds the same speed bound, or (after
  t0 + T_SETTLE, where phi_ref >= half its maximum) the true |phi_r| leaves [0.5, 2] x phi_ref;
  ``diverged_at``: the earlier of the two; None if never. Judging only the estimates missed an
  EKF run whose true flux swung between 0.3 and 3.6 x its reference (issue 8).
* ``flux_true_dev_max``: max |phi/phi_ref - 1| of the true flux over the same samples.
* ``recovered`` (a fault present): not diverged, ``recovery_time`` not None, and over the last
  0.5 s of the recovery window the true flux within 10 % of phi_ref and |omega_hat - omega| <
  max(2 % |omega_ref|, 1 rad/s): true states and estimates both.
* ``fault_dev_rmse`` / ``fault_dev_max``: RMS / max of omega - omega_twin over [T_f, t_end]
  [rad/s], omega_twin the true speed of a fault-free twin run with the same seed (``--twins``;
  results.py runs the twins itself): the part of the speed error the fault causes. On ramps and
  parameter steps the plain tracking RMSE is dominated by errors that do not depend on the
  fault. None without a twin.

Fault onset T_f (when ``--fault-time`` is not given), :func:`fault_onset`: the first sample with
a nonzero dynamics fault f_s1/f_s2 (noise-free); else the first sample where the sensor error
|e| = hypot(e_alpha, e_beta) exceeds 8 sigma_n, sigma_n being the robust (MAD) noise level of
e_alpha/e_beta over the first 5 % of the run (at least 50 samples; 1e-9 A floor).  The recorded
sensor error includes the Gaussian sensor noise, which is always on in the paper scenario: for
Gaussian noise |e| > 8 sigma has probability ~1e-14 per sample, so noise alone never triggers,
while the paper's 0.6 A + 0.4 A harmonic (sigma_n ~ 0.016 A) is found at its first sample.  None
if no fault is found (post-fault metrics are then n/a).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

# the public API (tests, results, robustness, campaign), one module per concern
from imftc_bringup.reporting.decode import (  # noqa: F401
    NEEDED, ReportError, assemble_run, load_run, run_from_values)
from imftc_bringup.reporting.figures import ZOOM_AFTER, ZOOM_BEFORE, make_figures  # noqa: F401
from imftc_bringup.reporting.metrics import (  # noqa: F401
    FLUX_BAND, ONSET_K_SIGMA, RECON_SKIP, RECOVER_TAIL, T_SETTLE, compute_metrics,
    divergence_time, divergence_times, fault_deviation, fault_onset, flux_true_dev,
    identification_time, windows)
from imftc_bringup.reporting.verdicts import COMPARED, TIE_REL, _rank_value, compare  # noqa: F401
from imftc_bringup.reporting.writers import TABLES, write_report  # noqa: F401


def _threshold_from_scenario(path):
    from imftc_bringup.scenario import ScenarioError, load
    try:
        return float(load(path).ftc.threshold)
    except (ScenarioError, OSError, AttributeError) as e:
        raise ReportError(f'{path}: cannot read the FTC threshold ({e})') from None


def run_report(bags, out_dir, fault_time=None, labels=None, threshold=None, log=None,
               twins=None):
    """Load, measure, compare, plot and write; returns (runs, metrics, comparison).
    ``twins``: fault-free twin bags, one per bag or one for all (fault_deviation)."""
    if labels is not None and len(labels) != len(bags):
        raise ReportError(f'--labels: {len(labels)} labels for {len(bags)} bags')
    if twins and len(twins) not in (1, len(bags)):
        raise ReportError(f'--twins: {len(twins)} twins for {len(bags)} bags (give 1 or '
                          f'{len(bags)})')
    runs = []
    for i, b in enumerate(bags):
        t0 = time.perf_counter()
        runs.append(load_run(b, labels[i] if labels else None))
        if log:
            log(f'report: {b}: {len(runs[-1]["t"])} steps, observer {runs[-1]["meta"]["observer"]}'
                f' ({time.perf_counter() - t0:.1f} s)')
    seen = {}
    for r in runs:  # unique labels (two bags with the same file name)
        lab = r['meta']['label']
        if lab in seen:
            seen[lab] += 1
            r['meta']['label'] = f'{lab}#{seen[lab]}'
        else:
            seen[lab] = 1
    fts = [fault_time if fault_time is not None else fault_onset(r) for r in runs]
    twin_runs = [load_run(b) for b in twins] if twins else [None]
    if len(twin_runs) == 1:
        twin_runs = twin_runs * len(runs)
    metrics = [compute_metrics(r, ft, twin=tw) for r, ft, tw in zip(runs, fts, twin_runs)]
    for r, m in zip(runs, metrics):
        r['meta']['diverged_at'] = m['diverged_at']
    comparison = compare(metrics)
    os.makedirs(out_dir, exist_ok=True)
    figures = make_figures(out_dir, runs, fts, threshold, metrics)
    write_report(out_dir, runs, metrics, comparison, figures, threshold)
    return runs, metrics, comparison


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog='report.sh', description='Compare recorded runs (metrics table + figures).')
    ap.add_argument('bags', nargs='+', metavar='BAG', help='MCAP bags (recorder or sim)')
    ap.add_argument('--out', required=True, help='output directory')
    ap.add_argument('--fault-time', type=float, default=None,
                    help='fault onset [s] (default: detected from /fault/truth)')
    ap.add_argument('--labels', nargs='+', default=None,
                    help='one label per bag (default: file names)')
    ap.add_argument('--threshold', type=float, default=None,
                    help='residual threshold to draw [A] (default: from --scenario, if given)')
    ap.add_argument('--scenario', default=None, help='scenario YAML (for the threshold)')
    ap.add_argument('--twins', nargs='+', default=None, metavar='BAG',
                    help='fault-free twin run(s), same seed: one per bag or one for all '
                         '(fault-induced deviation RMS(omega - omega_twin))')
    ap.add_argument('--quiet', action='store_true')
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    log = None if a.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    try:
        if a.fault_time is not None and not math.isfinite(a.fault_time):
            raise ReportError(f'--fault-time: must be a finite number, got {a.fault_time}')
        thr = a.threshold
        if thr is None and a.scenario:
            thr = _threshold_from_scenario(a.scenario)
        _runs, metrics, comparison = run_report(a.bags, a.out, a.fault_time, a.labels, thr, log,
                                                a.twins)
    except ReportError as e:
        print(f'report: {e}', file=sys.stderr)
        return 2
    if log:
        for s in comparison['text']:
            log('report: ' + s)
        log(f'report: wrote {os.path.join(a.out, "report.md")} and figures in '
            f'{time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
