"""Report, metrics of one run (definitions: the module docstring of imftc_bringup/report.py).
Not in the paper."""
from __future__ import annotations

import math

import numpy as np

from imftc_bringup.reporting.decode import ReportError

T_SETTLE = 0.5          # s after the first sample: end of the flux build-up (see module doc)
RECON_SKIP = 0.2        # s after T_f before the reconstruction error is measured
ONSET_K_SIGMA = 8.0     # fault onset: |e| above this many noise sigmas
FLUX_BAND = (0.5, 2.0)  # true |phi_r| / phi_ref outside this: the drive is lost (diverged)
RECOVER_TAIL = 0.5      # s: the last part of the recovery window, where 'recovered' is judged


def fault_onset(run, k_sigma=ONSET_K_SIGMA):
    """Fault onset time from /fault/truth (rule in the module docstring); None if no fault."""
    t = run['t']
    fs = (run['f_s1'] != 0) | (run['f_s2'] != 0)
    if fs.any():
        return float(t[int(np.argmax(fs))])
    ea, eb = run['e_alpha'], run['e_beta']
    n0 = min(len(t), max(50, int(0.05 * len(t))))
    sig = []
    for e in (ea[:n0], eb[:n0]):
        e = e[np.isfinite(e)]
        sig.append(1.4826 * float(np.median(np.abs(e - np.median(e)))) if len(e) else 0.0)
    thr = max(k_sigma * math.hypot(*sig), 1e-9)
    with np.errstate(invalid='ignore'):
        hit = np.hypot(ea, eb) > thr
    if not hit.any():
        return None
    return float(t[int(np.argmax(hit))])


def _rms(e):
    if e.size == 0:
        return None
    with np.errstate(all='ignore'):
        return float(np.sqrt(np.mean(np.square(e))))


def divergence_times(run, t_settle=T_SETTLE):
    """{'est': t, 'true': t}: first time the ESTIMATES, resp. the TRUE states, leave physical
    bounds (module docstring); None if never.

    Estimates: non-finite, |omega_hat - omega| > max(0.5 max|omega_ref|, 50) rad/s or
    |phi_hat| > 5 max(phi_ref). True states (an observer that agrees with a plant gone wrong
    is not a healthy drive): non-finite, |omega_ref - omega| above the same speed bound, or,
    from t0 + t_settle on, |phi| outside [FLUX_BAND] x phi_ref wherever phi_ref is at least half
    its maximum (the flux is regulated to phi_ref, so a factor 2 either way is a lost drive).
    """
    out = {}
    t = run['t']
    with np.errstate(all='ignore'):
        ref_max = float(np.nanmax(np.abs(run['omega_ref']))) if len(t) else 0.0
        phi_max = float(np.nanmax(np.abs(run['phi_ref'])))
        w_bound = max(0.5 * ref_max, 50.0)
        bad = ~np.isfinite(run['omega_hat'])
        for k in ('phi_hat', 'i_hat_alpha', 'i_hat_beta'):
            bad |= ~np.isfinite(run[k])
        bad |= np.abs(run['omega_hat'] - run['omega']) > w_bound
        bad |= run['phi_hat'] > 5.0 * max(phi_max, 0.1)
        bad |= ~np.isfinite(run['omega']) | ~np.isfinite(run['phi'])
        out['est'] = bad
        bad = ~np.isfinite(run['omega']) | ~np.isfinite(run['phi'])
        for k in ('i_s_alpha', 'i_s_beta'):
            bad |= ~np.isfinite(run[k])
        bad |= np.abs(run['omega_ref'] - run['omega']) > w_bound
        regulated = (t >= t[0] + t_settle) & (run['phi_ref'] >= 0.5 * phi_max) & (phi_max > 0)
        ratio = run['phi'] / np.where(regulated, run['phi_ref'], 1.0)
        bad |= regulated & ~((ratio >= FLUX_BAND[0]) & (ratio <= FLUX_BAND[1]))
        out['true'] = bad
    return {k: (float(t[int(np.argmax(b))]) if b.any() else None) for k, b in out.items()}


def divergence_time(run):
    """First t where the estimates or the true states leave physical bounds; None if never."""
    ts = [x for x in divergence_times(run).values() if x is not None]
    return min(ts) if ts else None


def fault_deviation(run, twin, fault_time):
    """(RMS, max) of omega - omega_twin over [T_f, end] [rad/s]: the speed deviation the fault
    causes, against a fault-free twin run with the same seed (same noise, same reference, same
    parameter changes), so errors that do not depend on the fault (ramps, Rs/Rr steps) cancel.
    (None, None) without a twin or a fault; NaN if either run is not finite there."""
    if twin is None or fault_time is None:
        return None, None
    n = min(len(run['t']), len(twin['t']))
    if not np.allclose(run['t'][:n], twin['t'][:n], rtol=0, atol=1e-9):
        raise ReportError(f'{twin["meta"]["label"]}: the twin run has other sample times')
    post = run['t'][:n] >= fault_time
    if not post.any():
        return None, None
    with np.errstate(all='ignore'):
        d = (run['omega'][:n] - twin['omega'][:n])[post]
        if not np.all(np.isfinite(d)):
            return math.nan, math.nan
        return _rms(d), float(np.max(np.abs(d)))


def identification_time(run, true_hz, fault_time, tol=0.02):
    """First time after fault_time from which, to the end of the run, every true fault
    frequency has an identified one (/control/ftc f1..f4_hz) within tol (relative) and no
    identified frequency is spurious (farther than tol from all true ones); minus fault_time
    [s]. None if that never holds."""
    t, F = run['t'], run['f_id']
    true_hz = np.asarray(true_hz, float)
    ok = np.ones(len(t), bool)
    for f in true_hz:
        ok &= np.any(np.abs(F - f) <= tol * f, axis=1)
    for j in range(F.shape[1]):
        fj = F[:, j]
        ok &= (fj == 0) | np.any(np.abs(fj[:, None] - true_hz[None, :])
                                 <= tol * true_hz[None, :], axis=1)
    ok &= t >= fault_time
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[bad[-1] + 1] - fault_time) if len(bad) else 0.0


def flux_true_dev(run, t_settle=T_SETTLE):
    """max |phi/phi_ref - 1| of the TRUE rotor flux from t0 + t_settle on (where phi_ref is at
    least half its maximum); None if there is no such sample."""
    t = run['t']
    phi_max = float(np.nanmax(np.abs(run['phi_ref'])))
    m = (t >= t[0] + t_settle) & (run['phi_ref'] >= 0.5 * phi_max) & (phi_max > 0)
    if not m.any():
        return None
    with np.errstate(all='ignore'):
        d = np.abs(run['phi'][m] / run['phi_ref'][m] - 1.0)
        return float(np.max(d)) if np.all(np.isfinite(d)) else math.nan


def windows(run, fault_time, t_settle=T_SETTLE):
    """{'pre', 'post', 'param'}: boolean masks of the metric windows (module docstring)."""
    t = run['t']
    start = t[0] + t_settle
    if fault_time is None:
        pre = t >= start
        post = np.zeros(len(t), bool)
    else:
        pre = (t >= start) & (t < fault_time)
        post = t >= fault_time
    Rs0 = run['Rs'][0]
    param = run['Rs'] > Rs0 * (1 + 1e-9) + 1e-12
    return {'pre': pre, 'post': post, 'param': param}


def compute_metrics(run, fault_time, t_settle=T_SETTLE, twin=None):
    """Flat dict of the metrics of one run (definitions in the module docstring); ``twin``: the
    fault-free run with the same seed (:func:`fault_deviation`), optional."""
    t = run['t']
    meta = run['meta']
    m = dict(label=meta['label'], observer=meta['observer'], ftc=meta['ftc'],
             fault_class=meta['fault_class'], duration=float(t[-1] - t[0]),
             fault_time=fault_time)
    w = windows(run, fault_time, t_settle)
    with np.errstate(all='ignore'):
        e_track = run['omega_ref'] - run['omega']
        e_est = run['omega_hat'] - run['omega']
        e_flux = run['phi_hat'] - run['phi']
        e_ftrack = run['phi_ref'] - run['phi']
        for name, mask in w.items():
            m[f'speed_track_rmse_{name}'] = _rms(e_track[mask])
            m[f'speed_est_rmse_{name}'] = r = _rms(e_est[mask])
            mean_ref = float(np.mean(np.abs(run['omega_ref'][mask]))) if mask.any() else 0.0
            m[f'speed_est_pct_{name}'] = (100.0 * r / mean_ref) if (r is not None and
                                                                     mean_ref > 0) else None
            m[f'flux_est_rmse_{name}'] = _rms(e_flux[mask])
            m[f'flux_track_rmse_{name}'] = _rms(e_ftrack[mask])
    det = run['detected'] > 0.5
    m['false_alarm'] = False
    m['false_alarm_time'] = None
    m['detection_delay'] = None
    if fault_time is None:
        if det.any():
            m['false_alarm'] = True
            m['false_alarm_time'] = float(t[int(np.argmax(det))])
    else:
        before = det & (t < fault_time)
        if before.any():
            m['false_alarm'] = True
            m['false_alarm_time'] = float(t[int(np.argmax(before))])
        else:
            after = det & (t >= fault_time)
            if after.any():
                m['detection_delay'] = float(t[int(np.argmax(after))] - fault_time)
    # fault reconstruction
    m['recon_rel_error'] = None
    if fault_time is not None:
        win = t >= fault_time + RECON_SKIP
        if meta['fault_class'] == 'dynamics':
            use_d = np.any(run['d_next_alpha'] != 0) or np.any(run['d_next_beta'] != 0)
            ea, eb = ((run['d_next_alpha'], run['d_next_beta']) if use_d else
                      (run['f_hat_alpha'], run['f_hat_beta']))
            ta, tb = run['f_s1'], run['f_s2']
        else:
            ea, eb = run['f_hat_alpha'], run['f_hat_beta']
            ta, tb = run['e_alpha'], run['e_beta']
        if win.any():
            with np.errstate(all='ignore'):
                num = _rms(np.concatenate([(ea - ta)[win], (eb - tb)[win]]))
                den = _rms(np.concatenate([ta[win], tb[win]]))
            if den is not None and not math.isfinite(den):
                m['recon_rel_error'] = math.nan           # the run diverged: say so
            elif den and den > 0:
                m['recon_rel_error'] = num / den
    # recovery and worst error after the fault
    m['recovery_time'] = None
    m['max_track_err_post'] = None
    if fault_time is not None and w['post'].any():
        with np.errstate(all='ignore'):
            m['max_track_err_post'] = float(np.max(np.abs(e_track[w['post']])))
        chg = np.flatnonzero(w['param'] & (t >= fault_time))
        t_end = t[chg[0]] if len(chg) else np.inf
        win = (t >= fault_time) & (t < t_end)
        if win.any():
            with np.errstate(all='ignore'):
                tol = np.maximum(0.01 * np.abs(run['omega_ref'][win]), 0.5)
                out = ~(np.abs(e_track[win]) < tol)      # NaN counts as out of band
            tw = t[win]
            if not out.any():
                m['recovery_time'] = 0.0
            elif not out[-1]:
                last = int(np.flatnonzero(out)[-1])
                m['recovery_time'] = float(tw[last + 1] - fault_time)
    dv = divergence_times(run, t_settle)
    m['diverged_est_at'], m['diverged_true_at'] = dv['est'], dv['true']
    ts = [x for x in dv.values() if x is not None]
    m['diverged_at'] = min(ts) if ts else None
    m['flux_true_dev_max'] = flux_true_dev(run, t_settle)
    m['recovered'] = None
    if fault_time is not None and w['post'].any():
        m['recovered'] = _recovered(run, m, fault_time, t_settle)
    m['fault_dev_rmse'], m['fault_dev_max'] = fault_deviation(run, twin, fault_time)
    return m


def _recovered(run, m, fault_time, t_settle):
    """'Recovered' on the true states AND the estimates: not diverged, the true speed back in
    its band (recovery_time), and over the last RECOVER_TAIL of the recovery window the true flux
    within 10 % of phi_ref and |omega_hat - omega| below max(2 % |omega_ref|, 1 rad/s)."""
    if m['diverged_at'] is not None or m['recovery_time'] is None:
        return False
    t = run['t']
    w = windows(run, fault_time, t_settle)
    chg = np.flatnonzero(w['param'] & (t >= fault_time))
    t_end = t[chg[0]] if len(chg) else t[-1] + 1.0
    tail = (t >= max(fault_time, t_end - RECOVER_TAIL)) & (t < t_end)
    if not tail.any():
        return False
    with np.errstate(all='ignore'):
        flux_ok = np.all(np.abs(run['phi'][tail] / run['phi_ref'][tail] - 1.0) < 0.1)
        est_ok = np.all(np.abs(run['omega_hat'][tail] - run['omega'][tail])
                        < np.maximum(0.02 * np.abs(run['omega_ref'][tail]), 1.0))
    return bool(flux_ok and est_ok)
