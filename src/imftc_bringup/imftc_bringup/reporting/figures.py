"""Report, figures in the style of the paper's Figs. 2-5 (full run and zoom around the fault,
runs overlaid), written with matplotlib (Agg) into the report directory."""
from __future__ import annotations

import math
import os
import warnings

import numpy as np

from imftc_bringup.reporting.metrics import divergence_time

ZOOM_BEFORE, ZOOM_AFTER = 0.2, 0.6   # zoom window [T_f - 0.2, T_f + 0.6] (11.8-12.6 s)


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
