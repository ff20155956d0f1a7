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
import csv
import json
import math
import os
import struct
import sys
import time
import warnings

import numpy as np

from imftc_common import contract as C
from imftc_common.bag import BagError, BagReader

T_SETTLE = 0.5          # s after the first sample: end of the flux build-up (see module doc)
RECON_SKIP = 0.2        # s after T_f before the reconstruction error is measured
ONSET_K_SIGMA = 8.0     # fault onset: |e| above this many noise sigmas
TIE_REL = 0.02          # observer comparison: values within 2 % of each other are a tie
FLUX_BAND = (0.5, 2.0)  # true |phi_r| / phi_ref outside this: the drive is lost (diverged)
RECOVER_TAIL = 0.5      # s: the last part of the recovery window, where 'recovered' is judged
ZOOM_BEFORE, ZOOM_AFTER = 0.2, 0.6   # zoom window [T_f - 0.2, T_f + 0.6] (11.8-12.6 s)

NEEDED = (C.MOTOR_STATE, C.CURRENT_MEASURED, C.FAULT_TRUTH, C.ESTIMATE, C.VOLTAGE, C.FTC,
          C.REFERENCE, C.LOAD_TORQUE, C.EV_STATE)


class ReportError(Exception):
    """A problem with an input: one line, printed by main() with exit code 2."""


# ---------------------------------------------------------------------------------------------
# Decoding: vectorised over all messages of a topic, layout taken from the contract codec
# ---------------------------------------------------------------------------------------------
class _Layout:
    """Byte layout of one (topic, frame_id) payload, found by encoding a probe with the codec.

    Not in the paper.  The contract's encoder writes a fixed-size payload in which only the
    stamp (bytes 4..12) and the value doubles vary; every other byte is constant.  Encoding
    distinctive probe values tells where each value sits, and the constant bytes let all rows
    of a topic be validated at once (the same check JointStateCodec.decode does per message).
    """

    def __init__(self, encoder, fields):
        probe_vals = [1234.5 + 0.015625 * i for i in range(len(fields))]
        blob = encoder.encode(0, probe_vals)
        self.size = len(blob)
        self.offsets = []
        for v in probe_vals:
            off = blob.find(struct.pack('<d', v))
            if off < 0:
                raise AssertionError('probe value not found in the encoded payload')
            self.offsets.append(off)
        const = np.ones(self.size, bool)
        const[4:12] = False
        for off in self.offsets:
            const[off:off + 8] = False
        self.const_idx = np.flatnonzero(const)
        self.const_bytes = np.frombuffer(blob, np.uint8)[self.const_idx]

    def matches(self, rows):
        return (rows[:, self.const_idx] == self.const_bytes).all(axis=1)


def _layouts(topic):
    """{frame_id: _Layout} of a topic ('' for topics without a variable frame)."""
    codec = C.codec(topic)
    if isinstance(codec, C.JointStateAnyFrame):
        return {f: _Layout(codec.encoder(f), topic.fields) for f in C.OBSERVER_NAMES}
    return {'': _Layout(codec, topic.fields)}


def _f64(rows, off):
    return np.ascontiguousarray(rows[:, off:off + 8]).view('<f8')[:, 0]


def _decode_topic(path, topic, payloads):
    """(stamps_ns int64, {field: float array}, frame index array, frame names) for a topic."""
    layouts = _layouts(topic)
    names = list(layouts)
    n = len(payloads)
    sizes = np.fromiter(map(len, payloads), np.int64, n)
    stamps = np.empty(n, np.int64)
    values = {f: np.empty(n) for f in topic.fields}
    frame = np.full(n, -1, np.int8)
    for size in np.unique(sizes):
        sel = np.flatnonzero(sizes == size)
        if len(sel) == n:
            blob = b''.join(payloads)
        else:
            blob = b''.join(payloads[i] for i in sel)
        rows = np.frombuffer(blob, np.uint8).reshape(len(sel), int(size))
        for fi, name in enumerate(names):
            lay = layouts[name]
            if lay.size != size:
                continue
            m = lay.matches(rows)
            if not m.any():
                continue
            idx = sel[m]
            r = rows[m]
            frame[idx] = fi
            sec = np.ascontiguousarray(r[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
            nsec = np.ascontiguousarray(r[:, 8:12]).view('<u4')[:, 0].astype(np.int64)
            stamps[idx] = sec * C.NS_PER_S + nsec
            for f, off in zip(topic.fields, lay.offsets):
                values[f][idx] = _f64(r, off)
    bad = np.flatnonzero(frame < 0)
    if len(bad):
        i = int(bad[0])
        try:  # let the contract codec say what is wrong with the first bad payload
            C.codec(topic).decode(bytes(payloads[i]))
            why = 'unexpected layout'
        except C.ContractError as e:
            why = str(e)
        raise ReportError(f'{path}: {topic.name}: message {i} does not follow the contract '
                          f'({why})')
    return stamps, values, frame, names


def _read_bag(path, topics):
    """{topic name: [cdr payloads]} of the needed topics; ReportError on any bag problem."""
    if not os.path.exists(path):
        raise ReportError(f'{path}: no such file')
    try:
        with BagReader(path) as r:
            have = r.counts()
            for t in topics:
                if t.name not in have:
                    raise ReportError(f'{path}: bag lacks needed topic {t.name}')
                if have[t.name] == 0:
                    raise ReportError(f'{path}: topic {t.name} has no messages')
            out = {t.name: [] for t in topics}
            append = {k: v.append for k, v in out.items()}
            for name, _type, _lt, data in r.messages([t.name for t in topics]):
                append[name](data)
    except BagError as e:
        raise ReportError(str(e)) from None
    return out


def load_run(path, label=None, payloads=None):
    """Decode one bag into a dict of equal-length 1-D numpy arrays (+ ``meta``).

    Not in the paper.  Keys: t [s]; omega, omega_hat, omega_ref [rad/s]; phi (|phi_r| true),
    phi_hat (|phi_hat_r|), phi_ref [Wb]; phi_r_alpha/beta, phi_hat_alpha/beta; i_s_alpha/beta
    (true), i_meas_alpha/beta (measured), i_hat_alpha/beta (estimate), i_pred_alpha/beta [A];
    residual, detected (0/1), ftc_mode (contract.FTC_MODES index), ftc_phase (0, 1-3 = a-c),
    f_id (n x 4, identified fault frequencies [Hz], 0 = none), f_hat_alpha/beta,
    f_next_alpha/beta [A], d_next_alpha/beta [A/s],
    u_ad_alpha/beta [V]; e_alpha, e_beta (injected sensor error incl. noise) [A], f_s1, f_s2
    [A/s]; V_v [m/s], T_L, torque_e [N.m]; Rs, Rr [Ohm]; u_alpha, u_beta [V].
    ``meta`` (a dict, the only non-array entry): path, label, observer ('lo', 'ekf' or e.g.
    'lo->ekf' after a runtime swap, from the estimate's frame_id), ftc (True/False/None: FTC
    compensation seen after detection, None if never detected), fault_class, Ts, notes.
    """
    path = os.fspath(path)
    # payloads: {topic name: [cdr payloads]} already in memory (a campaign's simulator run)
    raw = _read_bag(path, NEEDED) if payloads is None else {t.name: payloads[t.name]
                                                             for t in NEEDED}
    dec = {}
    for t in NEEDED:
        dec[t.name] = _decode_topic(path, t, raw[t.name])
        raw[t.name] = None  # free the payloads early
    notes = []
    # align all topics on the stamps (identical for complete runs)
    ref_stamps = dec[C.MOTOR_STATE.name][0]
    same = all(len(d[0]) == len(ref_stamps) and np.array_equal(d[0], ref_stamps)
               for d in dec.values())
    if same and np.all(np.diff(ref_stamps) > 0):
        stamps = ref_stamps
        pick = {k: slice(None) for k in dec}
    else:
        common = None
        for d in dec.values():
            u = np.unique(d[0])
            common = u if common is None else np.intersect1d(common, u, assume_unique=True)
        stamps = common
        pick = {}
        for k, d in dec.items():
            order = np.argsort(d[0], kind='stable')
            s_sorted = d[0][order]
            first = np.searchsorted(s_sorted, common)
            pick[k] = order[first]
        notes.append(f'topics had different steps; {len(common)} common steps used '
                     f'(of {max(len(d[0]) for d in dec.values())})')
    if len(stamps) < 2:
        raise ReportError(f'{path}: fewer than 2 complete steps')

    def v(topic, field):
        return dec[topic.name][1][field][pick[topic.name]]

    # observer name(s) from the estimate's frame_id, in order of appearance
    E = C.ESTIMATE
    fr, names = dec[E.name][2][pick[E.name]], dec[E.name][3]
    change = np.flatnonzero(np.diff(fr)) + 1
    seq = [names[fr[0]]] + [names[fr[i]] for i in change]
    return assemble_run(v, stamps / C.NS_PER_S, '->'.join(seq), path, label, notes)


def assemble_run(v, t, observer, path='<memory>', label=None, notes=()):
    """The run dict of :func:`load_run` from ``v(topic, field) -> array`` (one value per step
    ``t``): used on a decoded bag and on the simulator's in-memory values
    (:func:`run_from_values`), so both give the same keys and definitions."""
    S, M, FT, E, V, F, R, L, EV = NEEDED
    run = {'t': np.asarray(t, float)}
    run['omega'] = v(S, 'omega')
    run['omega_hat'] = v(E, 'omega')
    run['omega_ref'] = v(R, 'omega_ref')
    for a in ('alpha', 'beta'):
        run[f'phi_r_{a}'] = v(S, f'phi_r_{a}')
        run[f'phi_hat_{a}'] = v(E, f'phi_r_{a}')
        run[f'i_s_{a}'] = v(S, f'i_s_{a}')
        run[f'i_meas_{a}'] = v(M, f'i_{a}')
        run[f'i_hat_{a}'] = v(E, f'i_s_{a}')
        run[f'i_pred_{a}'] = v(E, f'i_pred_{a}')
        run[f'e_{a}'] = v(FT, f'e_{a}')
        run[f'u_{a}'] = v(V, f'u_{a}')
        for f in ('f_hat', 'f_next', 'd_next', 'u_ad'):
            run[f'{f}_{a}'] = v(F, f'{f}_{a}')
    with np.errstate(all='ignore'):
        run['phi'] = np.hypot(run['phi_r_alpha'], run['phi_r_beta'])
        run['phi_hat'] = np.hypot(run['phi_hat_alpha'], run['phi_hat_beta'])
    run['phi_ref'] = v(R, 'phi_ref')
    run['residual'] = v(F, 'residual')
    run['detected'] = v(F, 'detected')
    run['ftc_mode'] = v(F, 'mode')
    run['ftc_phase'] = v(F, 'phase')
    run['f_id'] = np.stack([v(F, f'f{j}_hz') for j in range(1, 5)], axis=1)
    run['f_s1'] = v(FT, 'f_s1')
    run['f_s2'] = v(FT, 'f_s2')
    run['V_v'] = v(EV, 'V_v')
    run['T_L'] = v(L, 'T_L')
    run['torque_e'] = v(S, 'torque_e')
    run['Rs'] = v(S, 'Rs')
    run['Rr'] = v(S, 'Rr')
    dyn = bool(np.any(run['f_s1'] != 0) or np.any(run['f_s2'] != 0))
    fault_class = 'dynamics' if dyn else 'sensor'
    det = run['detected'] > 0.5
    if det.any():
        after = slice(int(np.argmax(det)), None)
        if dyn:
            comp = (np.any(run['u_ad_alpha'][after] != 0) or np.any(run['u_ad_beta'][after] != 0)
                    or np.any(run['d_next_alpha'][after] != 0))
        else:
            comp = np.any(run['f_next_alpha'][after] != 0) or np.any(run['f_next_beta'][after] != 0)
        ftc = bool(comp)
    else:
        ftc = None
    if label is None:
        label = os.path.splitext(os.path.basename(path))[0]
    Ts = float(np.median(np.diff(run['t'])))
    run['meta'] = dict(path=path, label=label, observer=observer, ftc=ftc,
                       fault_class=fault_class, Ts=Ts, notes=list(notes))
    return run


def run_from_values(values, observer, label=None):
    """Run dict from the simulator's per-step values without a bag: ``values`` maps a topic
    name to a list (one entry per step) of its field tuples (contract order), '/clock' excepted
    (the time is ``k Ts``, given as ``values['t']``)."""
    cols = {}

    def v(topic, field):
        key = topic.name
        if key not in cols:
            cols[key] = np.asarray(values[key], float).reshape(len(values['t']), -1)
        return cols[key][:, topic.fields.index(field)]
    return assemble_run(v, values['t'], observer, '<memory>', label)


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# Output: markdown, CSV, JSON
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# Figures (paper Figs. 2-5 style: full run + zoom around the fault, runs overlaid)
# ---------------------------------------------------------------------------------------------
def _decimate(t, y, n_buckets=2500):
    """Min/max envelope decimation (keeps the band of fast oscillations and the peaks)."""
    n = len(t)
    if n <= 2 * n_buckets:
        return t, y
    k = n // n_buckets
    m = n_buckets * k
    tb = t[:m].reshape(n_buckets, k)
    yb = y[:m].reshape(n_buckets, k)
    with np.errstate(all='ignore'), warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        lo = yb.min(axis=1)
        hi = yb.max(axis=1)
    tt = np.repeat(tb[:, 0] + 0.5 * (tb[:, -1] - tb[:, 0]), 2)
    yy = np.empty(2 * n_buckets)
    yy[0::2] = lo
    yy[1::2] = hi
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


class _Lim:
    """Robust y-limits from the valid (not diverged) part of every plotted array."""

    def __init__(self):
        self.lo, self.hi = math.inf, -math.inf

    def add(self, y, valid=None):
        y = y if valid is None else y[valid]
        y = y[np.isfinite(y)]
        if y.size:
            a, b = np.percentile(y, [0.02, 99.98]) if y.size > 5000 else (y.min(), y.max())
            self.lo, self.hi = min(self.lo, float(a)), max(self.hi, float(b))

    def apply(self, ax, pad=0.08):
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
            return
        span = self.hi - self.lo
        if span <= 0:
            span = max(abs(self.hi), 1.0) * 0.1
        ax.set_ylim(self.lo - pad * span, self.hi + pad * span)


def _zoom_window(runs, fault_time):
    t0 = min(r['t'][0] for r in runs)
    t1 = max(r['t'][-1] for r in runs)
    if fault_time is None:
        c = 0.5 * (t0 + t1)
        return max(t0, c - ZOOM_BEFORE), min(t1, c + ZOOM_AFTER)
    return max(t0, fault_time - ZOOM_BEFORE), min(t1, fault_time + ZOOM_AFTER)


def make_figures(out_dir, runs, fault_times, threshold=None, metrics=None, dpi=100):
    """Write the five PNG figures (paper Figs. 2-5 style); returns their file names.

    Not in the paper.  Runs are overlaid (one colour each); a run that diverges is drawn up to
    its ``diverged_at`` time and marked with an x there, so that it cannot swamp the axes.  The
    run with the largest speed-estimation error is drawn first (underneath), the best on top.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    colors = plt.get_cmap('tab10').colors
    n = len(runs)
    labels, cut = [], []
    for r in runs:
        d = r['meta']['diverged_at'] if 'diverged_at' in r['meta'] else divergence_time(r)
        r['meta']['diverged_at'] = d
        labels.append(r['meta']['label'] + (f' (diverges {d:.2f} s)' if d is not None else ''))
        cut.append(None if d is None else int(np.searchsorted(r['t'], d, side='right')))
    # drawing order: largest speed-estimation error (valid part) underneath
    score = []
    for i, r in enumerate(runs):
        with np.errstate(all='ignore'):
            e = (r['omega_hat'] - r['omega'])[:cut[i]]
            e = e[np.isfinite(e)]
            score.append(float(np.sqrt(np.mean(e * e))) if e.size else math.inf)
    # reference/truth traces (common to all runs) from the run valid the longest
    ref_i = max(range(n), key=lambda i: math.inf if cut[i] is None else cut[i])
    zo = {i: 2 + rank for rank, i in enumerate(sorted(range(n), key=lambda i: -score[i]))}
    ft_known = [x for x in fault_times if x is not None]
    T_f = ft_known[0] if ft_known else None
    z0, z1 = _zoom_window(runs, T_f)
    t_lo = min(r['t'][0] for r in runs)
    t_hi = max(r['t'][-1] for r in runs)
    delay = {}
    if metrics is not None:
        for i, m in enumerate(metrics):
            if m.get('detection_delay') is not None:
                delay[i] = f'delay {m["detection_delay"] * 1e3:.1f} ms'
            elif m.get('false_alarm'):
                delay[i] = f'false alarm {m["false_alarm_time"]:.3f} s'
            elif m.get('fault_time') is not None:
                delay[i] = 'not detected'

    def get(i, key, zoom, scale=1.0, deci=True):
        """(t, y) of run i: valid part only, zoom window or decimated full run."""
        r = runs[i]
        t, y = r['t'][:cut[i]], r[key][:cut[i]]
        if zoom:
            s = (t >= z0) & (t <= z1)
            t, y = t[s], y[s]
        elif deci:
            t, y = _decimate(t, y)
        return t, y * scale

    def mark_div(ax, i, t, y):
        if cut[i] is not None and len(t) and t[-1] >= ax.get_xlim()[0]:
            ax.plot([t[-1]], [y[-1]], 'x', color=colors[i % 10], ms=9, mew=2, zorder=30)

    def mark(ax):
        for x in sorted(set(ft_known)):
            ax.axvline(x, color='red', lw=0.8, ls=':', alpha=0.8, zorder=1)

    def finish(fig, name, axes):
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, name), dpi=dpi)
        plt.close(fig)
        return name

    def panel(ax, keys_styles, zoom, ref_key=None, ref_label='reference', scale=1.0,
              label_extra=None):
        lim = _Lim()
        if ref_key is not None:
            t, y = get(ref_i, ref_key, zoom, scale)
            ax.plot(t, y, color='k', lw=1.0, ls='-.', label=ref_label, zorder=40)
            lim.add(y)
        for i in range(n):
            for key, ls, suffix, lw in keys_styles:
                t, y = get(i, key, zoom, scale)
                lim.add(y)
                lab = labels[i] + (f' [{label_extra[i]}]' if label_extra and i in label_extra
                                   else '')
                ax.plot(t, y, color=colors[i % 10], ls=ls, lw=lw, zorder=zo[i],
                        label=f'{lab}: {suffix}' if suffix else lab)
                mark_div(ax, i, t, y)
        lim.apply(ax)
        if zoom:
            ax.set_xlim(z0, z1)
        else:
            ax.set_xlim(t_lo, t_hi)
        mark(ax)

    zoom_title = f'Zoom around the fault ({z0:.2f}-{z1:.2f} s)' if T_f is not None else \
        f'Zoom ({z0:.2f}-{z1:.2f} s, no fault found)'
    names = []
    # --- speed (paper Figs. 2 and 4, speed part) ----------------------------------------
    fig, axs = plt.subplots(3, 1, figsize=(11, 9.5), gridspec_kw=dict(height_ratios=[3, 3, 2]))
    for ax, zoom in ((axs[0], False), (axs[1], True)):
        panel(ax, (('omega', '-', 'real', 1.2), ('omega_hat', '--', 'estimated', 1.0)), zoom,
              'omega_ref')
        ax.set_ylabel('speed [rad/s]')
    axs[0].set_title('Reference, real and estimated rotor speed (full run)', fontsize=10)
    axs[1].set_title(zoom_title, fontsize=10)
    lim = _Lim()
    for i in range(n):
        t, a = get(i, 'omega_hat', False, deci=False)
        with np.errstate(all='ignore'):
            e = a - get(i, 'omega', False, deci=False)[1]
        lim.add(e)
        t, e = _decimate(t, e)
        axs[2].plot(t, e, color=colors[i % 10], lw=0.8, zorder=zo[i], label=labels[i])
        mark_div(axs[2], i, t, e)
    lim.apply(axs[2])
    axs[2].set_xlim(t_lo, t_hi)
    mark(axs[2])
    axs[2].set_ylabel('omega_hat - omega [rad/s]')
    axs[2].set_title('Speed-estimation error', fontsize=10)
    axs[2].set_xlabel('t [s]')
    axs[0].legend(fontsize=7, ncol=3, loc='lower right')
    axs[2].legend(fontsize=7, ncol=4, loc='upper left')
    names.append(finish(fig, 'fig_speed.png', axs))
    # --- flux (paper Figs. 2 and 4, flux part) ------------------------------------------
    fig, axs = plt.subplots(2, 1, figsize=(11, 7.5))
    for ax, zoom in ((axs[0], False), (axs[1], True)):
        panel(ax, (('phi', '-', '|phi_r| real', 1.2),
                   ('phi_hat', '--', '|phi_r| estimated', 1.0)), zoom, 'phi_ref')
        ax.set_ylabel('rotor flux modulus [Wb]')
    axs[0].set_title('Reference, real and estimated rotor flux modulus (full run)', fontsize=10)
    axs[1].set_title(zoom_title, fontsize=10)
    axs[1].set_xlabel('t [s]')
    axs[0].legend(fontsize=7, ncol=3, loc='lower right')
    names.append(finish(fig, 'fig_flux.png', axs))
    # --- currents (paper Figs. 3 and 5, current part) -----------------------------------
    for r in runs:
        if 'i_s_mod' not in r:
            with np.errstate(all='ignore'):
                r['i_s_mod'] = np.hypot(r['i_s_alpha'], r['i_s_beta'])
                r['i_hat_mod'] = np.hypot(r['i_hat_alpha'], r['i_hat_beta'])
    per_run = n <= 6   # zoom: one panel per run (12 overlaid traces are unreadable)
    nz = n if per_run else 1
    fig, axs = plt.subplots(1 + nz, 1, figsize=(11, 4.2 + 2.6 * nz),
                            gridspec_kw=dict(height_ratios=[1.6] + [1] * nz))
    panel(axs[0], (('i_s_mod', '-', '|i_s| real', 1.0), ('i_hat_mod', '--', '|i_s| estimated',
                                                         0.8)), False)
    axs[0].set_title('Stator current modulus |i_s| = hypot(i_alpha, i_beta), real and '
                     'estimated (full run, min/max envelope)', fontsize=10)
    axs[0].set_ylabel('|i_s| [A]')
    axs[0].legend(fontsize=7, ncol=2, loc='upper right')
    if per_run:
        lim = _Lim()
        for i in range(n):
            for key in ('i_s_alpha', 'i_meas_alpha', 'i_hat_alpha'):
                lim.add(get(i, key, True)[1])
        for i in range(n):
            ax = axs[1 + i]
            t, y = get(i, 'i_meas_alpha', True)
            ax.plot(t, y, color='0.55', lw=0.6, label='measured')
            t, y = get(i, 'i_s_alpha', True)
            ax.plot(t, y, color='k', lw=1.5, label='real')
            mark_div(ax, i, t, y)
            t, y = get(i, 'i_hat_alpha', True)
            ax.plot(t, y, color=colors[i % 10], lw=1.2, ls='--', label='estimated')
            mark_div(ax, i, t, y)
            lim.apply(ax)
            ax.set_xlim(z0, z1)
            mark(ax)
            ax.set_ylabel('i_s_alpha [A]')
            ax.legend(fontsize=7, ncol=3, loc='lower left', title=labels[i],
                      title_fontsize=7)
        axs[1].set_title(f'Real, measured and estimated alpha current per run, '
                         f'{zoom_title.lower()}', fontsize=10)
    else:
        panel(axs[1], (('i_s_alpha', '-', 'real', 1.6),
                       ('i_meas_alpha', '-', 'measured', 0.5),
                       ('i_hat_alpha', '--', 'estimated', 1.0)), True)
        axs[1].set_title(f'Real (thick), measured (thin) and estimated (dashed) alpha '
                         f'current, {zoom_title.lower()}', fontsize=10)
        axs[1].set_ylabel('i_s_alpha [A]')
        axs[1].legend(fontsize=7, ncol=3, loc='lower left')
    axs[-1].set_xlabel('t [s]')
    names.append(finish(fig, 'fig_currents.png', axs))
    # --- EV (paper Figs. 3 and 5, velocity part) ----------------------------------------
    fig, axs = plt.subplots(2, 1, figsize=(11, 7))
    panel(axs[0], (('V_v', '-', '', 1.1),), False, scale=3.6)
    axs[0].set_ylabel('vehicle speed V_v [km/h]')
    panel(axs[1], (('T_L', '-', '', 1.0),), False)
    axs[1].set_ylabel('load torque T_L [N.m]')
    axs[0].set_title('EV velocity (vehicle dynamics eq. 12-18) and load torque at the shaft',
                     fontsize=10)
    axs[1].set_xlabel('t [s]')
    axs[0].legend(fontsize=7, loc='lower right')
    names.append(finish(fig, 'fig_ev.png', axs))
    # --- FTC: residual, detection, reconstruction ---------------------------------------
    fig, axs = plt.subplots(4, 1, figsize=(11, 10.5),
                            gridspec_kw=dict(height_ratios=[2.2, 1, 2.5, 2.5]))
    panel(axs[0], (('residual', '-', '', 0.9),), True, label_extra=delay)
    if threshold is not None:
        axs[0].axhline(threshold, color='k', ls='--', lw=1.0, zorder=40,
                       label=f'threshold {threshold:g} A')
        lo_, hi_ = axs[0].get_ylim()
        axs[0].set_ylim(min(lo_, 0.0), max(hi_, 1.3 * threshold))
    axs[0].set_ylabel('residual e [A]')
    axs[0].set_title(f'Eq. 39 residual, latched detection flag and fault reconstruction, '
                     f'{zoom_title.lower()}', fontsize=10)
    axs[0].legend(fontsize=7, ncol=3, loc='upper left')
    for i in range(n):
        t, y = get(i, 'detected', True)
        axs[1].step(t, y + 0.04 * i, where='post', color=colors[i % 10], lw=1.2,
                    zorder=zo[i])
    axs[1].set_ylim(-0.15, 1.15 + 0.04 * n)
    axs[1].set_yticks([0, 1])
    axs[1].set_ylabel('detected')
    axs[1].set_xlim(z0, z1)
    mark(axs[1])
    dyn = runs[0]['meta']['fault_class'] == 'dynamics'
    for ax, ch in ((axs[2], 'alpha'), (axs[3], 'beta')):
        true_key = ('f_s1' if ch == 'alpha' else 'f_s2') if dyn else f'e_{ch}'
        keyname = {}
        for i, r in enumerate(runs):
            use_d = dyn and np.any(r[f'd_next_{ch}'] != 0)
            keyname[i] = f'd_next_{ch}' if use_d else f'f_hat_{ch}'
        lim = _Lim()
        t, y = get(ref_i, true_key, True)
        ax.plot(t, y, color='k', lw=1.6, zorder=1.5,
                label='true fault ' + ('f_s (eq. 1)' if dyn else '(sensor error incl. noise)'))
        lim.add(y)
        for i in range(n):
            t, y = get(i, keyname[i], True)
            ax.plot(t, y, color=colors[i % 10], lw=1.0, ls='--', zorder=zo[i],
                    label=f'{labels[i]}: {keyname[i]}')
            lim.add(y)
            mark_div(ax, i, t, y)
        lim.apply(ax)
        ax.set_xlim(z0, z1)
        mark(ax)
        ax.set_ylabel(f'{ch} fault [{"A/s" if dyn else "A"}]')
        ax.legend(fontsize=7, ncol=3, loc='upper left')
    axs[3].set_xlabel('t [s]')
    names.append(finish(fig, 'fig_ftc.png', axs))
    return names


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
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
