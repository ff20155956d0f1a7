"""Issue 8 evaluation: FTC without an oracle, measured as a user would (monolithic simulator).

Not in the paper. Every case is a variant of ros_ws/scenarios/paper.yaml (same motor, vehicle,
controller, observers and FTC settings unless the case says otherwise), run in-process with
:func:`imftc_bringup.sim.simulate` (no bag: the per-step values go straight to
:func:`imftc_bringup.report.run_from_values`, the same run dict and metrics as ``report.sh``
computes from a bag). Each faulty run is measured against a fault-free TWIN run with the same
seed (same noise draws, reference and parameter changes): ``fault_dev_rmse`` =
RMS(omega - omega_twin) after onset, and the FTC's cut of it, 1 - dev(FTC on)/dev(FTC off).

    scripts/robustness.sh [--cases mismatch,tones,phase,paper] [--seeds 1] [--observers lo,ekf]
                          [--factors 0.7,1.0,1.5,2.0] [--workers 1] [--duration D]

Cases (ros_ws/scenarios/ holds one file of each, for sim.sh / run_graph.sh):

* ``mismatch``: no fault, the plant's Rs = Rr x factor for the whole run (the observers and
  the controller keep the nominal values), on two profiles: ``reversal`` (0 -> 50 -> -50 -> 0
  rad/s at 40 rad/s^2, through zero speed under the vehicle load) and ``hold5`` (5 rad/s held).
  Checked: no false alarm, stable (estimates and true states), true flux within +-5 % of its
  reference after build-up (factors 0.7-1.5) or +-10 % (2.0).
* ``tones``: the paper profile with a harmonic fault of two tones the FTC is not told
  (13 Hz 0.6 A, 41 Hz 0.4 A) and ``ftc.frequencies_hz: auto``; FTC on against off against the
  twin.
* ``phase``: ONE phase-sensor fault from 12 s instead of the paper's harmonic (offset 0.5 A,
  gain 0.7, stuck, drop-out to 0, 17 Hz 0.5 A harmonic) on phase a, b or c (16 s runs by
  default). Checked: the right phase isolated within 50 ms, fault-induced deviation cut.
* ``paper``: paper.yaml itself (issue 2's figures: detection, false alarm, 12-20 s tracking
  RMSE cut).

The fault-induced deviation cut is 1 - RMS(omega_on - omega_twin) / RMS(omega_off - omega_twin)
over [T_f, end]; identification: first time after onset from which every tone is identified
within 2 % to the end (report.identification_time); isolation: first sample with a phase in
/control/ftc, minus the onset.
"""
from __future__ import annotations

import argparse
import copy
import math
import multiprocessing
import os
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(os.environ.get('IMFTC_ROOT') or pathlib.Path(__file__).resolve().parents[3])
SCENARIOS = ROOT / 'ros_ws' / 'scenarios'

PROFILES = {
    # through zero speed twice (50 -> -50 at 40 rad/s^2), under the vehicle load
    'reversal': dict(points=[[0.0, 0.0], [0.5, 0.0], [1.75, 50.0], [3.0, 50.0], [5.5, -50.0],
                             [6.5, -50.0], [7.75, 0.0], [9.0, 0.0]], duration=9.0),
    # a low speed held: the LO's flux is most sensitive to Rs there (back-EMF ~ Rs i)
    'hold5': dict(points=[[0.0, 0.0], [0.5, 0.0], [0.625, 5.0], [8.0, 5.0]], duration=8.0),
}
FACTORS = (0.7, 1.0, 1.5, 2.0)
FLUX_TOL = {0.7: 0.05, 1.0: 0.05, 1.5: 0.05, 2.0: 0.10}
UNKNOWN_TONES = ({'frequency_hz': 13.0, 'amplitude': 0.6, 'phase': 0.0},
                 {'frequency_hz': 41.0, 'amplitude': 0.4, 'phase': 0.5})


def base_raw():
    import yaml
    return yaml.safe_load((SCENARIOS / 'paper.yaml').read_text())


def without_faults(raw):
    """The fault-free twin: the same scenario with every sensor fault but the noise removed
    and no dynamics fault (the noise draws are then the same, sample by sample: the injector's
    generator is only used by the noise faults)."""
    tw = copy.deepcopy(raw)
    f = tw.get('faults') or {}
    tw['faults'] = {'sensor': [x for x in (f.get('sensor') or []) if x['type'] == 'noise']}
    tw['scenario']['name'] = 'twin'
    return tw


def mismatch_raw(profile, factor, seed=1, noise_scale=1.0):
    raw = base_raw()
    p = PROFILES[profile]
    raw['scenario'].update(name=f'mismatch_{profile}_{factor:g}', duration=p['duration'],
                           seed=seed)
    raw['reference']['points'] = p['points']
    raw['parameter_change'] = {'start': 0.0, 'end': 1.0e9, 'Rs_factor': factor,
                               'Rr_factor': factor}
    raw['faults'] = {'sensor': [{'type': 'noise', 'channel': c, 'start': 0.0,
                                 'std': 0.02 * noise_scale} for c in 'abc']}
    return raw


def tones_raw(seed=1, duration=None):
    raw = base_raw()
    raw['scenario'].update(name='unknown_tones', seed=seed)
    if duration:
        raw['scenario']['duration'] = duration
    for f in raw['faults']['sensor']:
        if f['type'] == 'harmonic':
            f['components'] = [dict(c) for c in UNKNOWN_TONES]
    raw['ftc']['frequencies_hz'] = 'auto'
    return raw


PHASE_FAULTS = {
    'offset': {'type': 'offset', 'bias': 0.5},
    'gain': {'type': 'gain', 'gain_error': -0.3},
    'stuck': {'type': 'stuck'},
    'dropout': {'type': 'dropout', 'value': 0.0},
    'harmonic': {'type': 'harmonic', 'components': [{'frequency_hz': 17.0, 'amplitude': 0.5}]},
}


def phase_raw(kind, phase, seed=1, duration=None):
    """The paper scenario with ONE phase-sensor fault (from 12 s) instead of its harmonic."""
    raw = base_raw()
    raw['scenario'].update(name=f'phase_{kind}_{phase}', seed=seed,
                           duration=duration or 16.0)
    f = dict(PHASE_FAULTS[kind], channel=phase, start=12.0)
    if kind == 'dropout':
        f = {'type': 'stuck', 'channel': phase, 'start': 12.0, 'value': 0.0}
    raw['faults']['sensor'] = [x for x in raw['faults']['sensor'] if x['type'] == 'noise'] + [f]
    return raw


def paper_raw(seed=1, duration=None):
    raw = base_raw()
    raw['scenario']['seed'] = seed
    if duration:
        raw['scenario']['duration'] = duration
    return raw


# ---------------------------------------------------------------------------------------------
def simulate_run(raw, observer, ftc, label):
    """One in-process run -> report run dict."""
    from imftc_bringup.report import run_from_values
    from imftc_bringup.sim import simulate
    from imftc_common import contract as C
    from imftc_bringup.scenario import parse
    scn = parse(copy.deepcopy(raw), f'{raw["scenario"]["name"]}.yaml')
    names = [t.name for t in C.ALL_TOPICS if t is not C.CLOCK]
    values = {n: [] for n in names}
    lists = [values[n] for n in names]

    def tap(k, v):
        for n, lst in zip(names, lists):
            lst.append(v[n])
    n = simulate(scn, observer, ftc, tap=tap)
    values['t'] = np.arange(n) * scn.run.Ts
    return scn, run_from_values(values, observer, label)


def job_run(job):
    """Worker: a run (and its twin, if asked), measured. job: dict(raw, observer, ftc, twin)."""
    from imftc_bringup.report import compute_metrics
    from imftc_bringup.results import fault_start
    t0 = time.perf_counter()
    scn, run = simulate_run(job['raw'], job['observer'], job['ftc'], job['key'])
    twin = job.get('twin_run')
    tf = fault_start(scn)
    m = compute_metrics(run, tf, twin=twin)
    m.update(key=job['key'], observer_cfg=job['observer'], ftc_enabled=job['ftc'],
             wall=time.perf_counter() - t0)
    return m, run


# ---------------------------------------------------------------------------------------------
def _pool(workers):
    return multiprocessing.get_context('fork').Pool(workers) if workers > 1 else None


def _map(pool, fn, jobs):
    return pool.map(fn, jobs) if pool else [fn(j) for j in jobs]


def case_mismatch(args, pool, out):
    jobs = []
    for prof in args.profiles:
        for fac in args.factors:
            for seed in args.seeds:
                for obs in args.observers:
                    raw = mismatch_raw(prof, fac, seed, args.noise_scale)
                    if args.duration:
                        raw['scenario']['duration'] = args.duration
                    jobs.append(dict(raw=raw, observer=obs, ftc=True,
                                     key=f'{prof} x{fac:g} s{seed} {obs}'))
    res = _map(pool, _metrics_only, jobs)
    out.append('## No fault, Rs = Rr x factor (zero false alarms, stable, true flux)\n')
    out.append('| run | false alarm | diverged (est / true) | max abs(phi/phi_ref - 1) | '
               'limit | speed-tracking RMSE [rad/s] | verdict |')
    out.append('|---|---|---|---|---|---|---|')
    n_ok = 0
    for job, m in zip(jobs, res):
        fac = job['raw']['parameter_change']['Rs_factor']
        tol = FLUX_TOL.get(fac, 0.10)
        dev = m['flux_true_dev_max']
        ok = (not m['false_alarm'] and m['diverged_at'] is None and dev is not None
              and math.isfinite(dev) and dev <= tol)
        n_ok += ok
        fa = f"at {m['false_alarm_time']:.3f} s" if m['false_alarm'] else 'none'
        out.append(f"| {m['key']} | {fa} | {_t(m['diverged_est_at'])} / "
                   f"{_t(m['diverged_true_at'])} | {_f(dev)} | {tol:g} | "
                   f"{_f(m['speed_track_rmse_pre'])} | {'PASS' if ok else 'FAIL'} |")
    out.append(f'\n{n_ok}/{len(jobs)} runs pass.\n')


def _metrics_only(job):
    return job_run(job)[0]


_TWINS = {}


def _faulty_vs_twin(job):
    """Twin run first (FTC on; it sees no fault), then FTC on and off against it."""
    from imftc_bringup.report import compute_metrics, identification_time
    from imftc_bringup.results import fault_start
    import json
    tw_raw = without_faults(job['raw'])
    key = (job['observer'], json.dumps(tw_raw, sort_keys=True, default=str))
    if key not in _TWINS:               # one twin per observer and scenario body, per process
        if len(_TWINS) > 4:
            _TWINS.clear()
        _TWINS[key] = simulate_run(tw_raw, job['observer'], True, 'twin')[1]
    twin = _TWINS[key]
    tw = compute_metrics(twin, None)
    out = {'twin_false_alarm': tw['false_alarm'], 'twin_diverged': tw['diverged_at']}
    for ftc in (True, False):
        scn, run = simulate_run(job['raw'], job['observer'], ftc, job['key'])
        tf = fault_start(scn)
        m = compute_metrics(run, tf, twin=twin)
        if ftc and job.get('tones'):
            m['ident_time'] = identification_time(run, job['tones'], tf)
            m['ident_at_1s'] = tuple(run['f_id'][np.searchsorted(run['t'], tf + 1.0)])
            m['ident_end'] = tuple(run['f_id'][-1])
        m['mode_end'] = int(run['ftc_mode'][-1])
        iso = np.flatnonzero(run['ftc_phase'] > 0)
        m['iso_time'] = float(run['t'][iso[0]] - tf) if len(iso) else None
        m['phase_end'] = int(run['ftc_phase'][-1])
        out[ftc] = m
    return out


def case_faulty(title, jobs, pool, out, extra_cols=()):
    res = _map(pool, _faulty_vs_twin, jobs)
    out.append(f'## {title}\n')
    out.append('| run | detection [ms] (on/off) | false alarm | dev. RMS off [rad/s] | '
               'dev. RMS on [rad/s] | cut | diverged (on) | recovered (on) |')
    out.append('|---|---|---|---|---|---|---|---|')
    cuts = []
    for job, r in zip(jobs, res):
        on, off = r[True], r[False]
        a, b = on['fault_dev_rmse'], off['fault_dev_rmse']
        cut = (1.0 - a / b) if (a is not None and b and math.isfinite(a) and math.isfinite(b)) \
            else None
        cuts.append(cut)
        det = '/'.join('never' if m['detection_delay'] is None else
                       f"{1e3 * m['detection_delay']:.1f}" for m in (on, off))
        fa = on['false_alarm'] or off['false_alarm'] or r['twin_false_alarm']
        out.append(f"| {job['key']} | {det} | {'YES' if fa else 'no'} | {_f(b)} | {_f(a)} | "
                   f"{'n/a' if cut is None else f'{100 * cut:.1f} %'} | "
                   f"{_t(on['diverged_at'])} | {on['recovered']} |")
        job['result'] = r
    return res, cuts


def case_paper(args, pool, out):
    jobs = [dict(raw=paper_raw(s, args.duration), observer=o, key=f'paper s{s} {o}')
            for s in args.seeds for o in args.observers]
    res, cuts = case_faulty('paper.yaml (issue 2: detection <= 50 ms, no false alarm, '
                            '12-20 s tracking RMSE cut >= 50 %)', jobs, pool, out)
    out.append('\n| run | tracking RMSE post, off [rad/s] | on [rad/s] | cut |')
    out.append('|---|---|---|---|')
    for job, r in zip(jobs, res):
        a, b = r[True]['speed_track_rmse_post'], r[False]['speed_track_rmse_post']
        out.append(f"| {job['key']} | {_f(b)} | {_f(a)} | {100 * (1 - a / b):.1f} % |")
    out.append('')


def case_tones(args, pool, out):
    tones = [c['frequency_hz'] for c in UNKNOWN_TONES]
    jobs = [dict(raw=tones_raw(s, args.duration), observer=o, key=f'13+41 Hz s{s} {o}',
                 tones=tones) for s in args.seeds for o in args.observers]
    res, _ = case_faulty('Two unknown tones (13 Hz 0.6 A, 41 Hz 0.4 A), ftc.frequencies_hz: '
                         'auto', jobs, pool, out)
    out.append('\n| run | identified within 2 % after [s] | identified 1 s after onset [Hz] | '
               'at the end [Hz] | mode at the end |')
    out.append('|---|---|---|---|---|')
    from imftc_common.contract import FTC_MODES
    for job, r in zip(jobs, res):
        m = r[True]
        fs = lambda v: ', '.join(f'{x:.3f}' for x in v if x)
        out.append(f"| {job['key']} | {_f(m['ident_time'])} | {fs(m['ident_at_1s'])} | "
                   f"{fs(m['ident_end'])} | {FTC_MODES[m['mode_end']]} |")
    out.append('')


def case_phase(args, pool, out):
    jobs = [dict(raw=phase_raw(k, ph, s, args.duration), observer=o, key=f'{k} {ph} s{s} {o}',
                 phase=ph) for s in args.seeds for k in PHASE_FAULTS for ph in 'abc'
            for o in args.observers]
    res, _ = case_faulty('One phase-sensor fault (offset 0.5 A, gain 0.7, stuck, drop-out to 0, '
                         '17 Hz 0.5 A) on phase a, b or c from 12 s', jobs, pool, out)
    out.append('\n| run | isolated phase | right | isolated after [ms] | mode at the end |')
    out.append('|---|---|---|---|---|')
    from imftc_common.contract import FTC_MODES
    n_ok = 0
    for job, r in zip(jobs, res):
        m = r[True]
        ok = m['phase_end'] == 'abc'.index(job['phase']) + 1 and m['iso_time'] is not None \
            and m['iso_time'] <= 0.050
        n_ok += ok
        iso = 'never' if m['iso_time'] is None else f"{1e3 * m['iso_time']:.1f}"
        out.append(f"| {job['key']} | {' abc'[m['phase_end']]} | {'yes' if ok else 'NO'} | "
                   f"{iso} | {FTC_MODES[m['mode_end']]} |")
    out.append(f'\n{n_ok}/{len(jobs)} runs: right phase isolated within 50 ms.\n')


def _f(v):
    if v is None:
        return 'n/a'
    if isinstance(v, float) and not math.isfinite(v):
        return 'NaN'
    return f'{v:.4g}'


def _t(v):
    return 'no' if v is None else f'{v:.3f} s'


CASES = {'mismatch': case_mismatch, 'tones': case_tones, 'paper': case_paper,
         'phase': case_phase}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='robustness.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--cases', default='mismatch,tones,phase,paper')
    ap.add_argument('--seeds', default='1', help='comma-separated, e.g. 1,2,3,4,5')
    ap.add_argument('--observers', default='lo,ekf')
    ap.add_argument('--factors', default=','.join(f'{f:g}' for f in FACTORS))
    ap.add_argument('--profiles', default=','.join(PROFILES))
    ap.add_argument('--noise-scale', type=float, default=1.0,
                    help='sensor noise x this (mismatch case; the issue asks up to 2)')
    ap.add_argument('--duration', type=float, default=None, help='shorter runs while tuning')
    ap.add_argument('--workers', type=int, default=1)
    ap.add_argument('--out', default=None, help='also write the tables to this file')
    a = ap.parse_args(argv)
    try:
        a.seeds = [int(s) for s in a.seeds.split(',')]
        a.factors = [float(s) for s in a.factors.split(',')]
        a.observers = a.observers.split(',')
        a.profiles = a.profiles.split(',')
        cases = a.cases.split(',')
        for c in cases:
            if c not in CASES:
                raise ValueError(f'--cases: unknown case {c!r} (expected {", ".join(CASES)})')
        for p in a.profiles:
            if p not in PROFILES:
                raise ValueError(f'--profiles: unknown profile {p!r}')
    except ValueError as e:
        print(f'robustness: {e}', file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    out = [f'# Issue 8 evaluation (`robustness.sh {" ".join(argv or sys.argv[1:])}`)\n']
    pool = _pool(a.workers)
    try:
        for c in cases:
            n0 = len(out)
            CASES[c](a, pool, out)
            print('\n'.join(out[n0:]), flush=True)
    finally:
        if pool:
            pool.close()
            pool.join()
    out.append(f'wall {time.perf_counter() - t0:.0f} s')
    print(out[-1])
    if a.out:
        pathlib.Path(a.out).write_text('\n'.join(out) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
