"""Report, decoding (see imftc_bringup/report.py for the definitions): a bag -> a run dict of
equal-length numpy arrays, vectorised over all messages of a topic, fields read by name through
the contract's payload dtype (contract.payload_dtype). Not in the paper."""
from __future__ import annotations

import os

import numpy as np

from imftc_common import contract as C
from imftc_common.bag import BagError, BagReader

NEEDED = (C.MOTOR_STATE, C.CURRENT_MEASURED, C.FAULT_TRUTH, C.ESTIMATE, C.VOLTAGE, C.FTC,
          C.REFERENCE, C.LOAD_TORQUE, C.EV_STATE)


class ReportError(Exception):
    """A problem with an input: one line, printed by main() with exit code 2."""


class _Layout:
    """Byte layout of one (topic, frame_id) payload, from the contract: the numpy dtype naming
    the stamp and the value fields (contract.payload_dtype) and the constant bytes around them,
    which let all rows of a topic be validated at once (the check JointStateCodec.decode does
    per message). Not in the paper."""

    def __init__(self, topic, frame_id=''):
        self.dtype = C.payload_dtype(topic, frame_id)
        self.size = self.dtype.itemsize
        self.const_idx, self.const_bytes = C.constant_bytes(topic, frame_id)

    def matches(self, rows):
        return (rows[:, self.const_idx] == self.const_bytes).all(axis=1)


def _layouts(topic):
    """{frame_id: _Layout} of a topic ('' for topics without a variable frame)."""
    codec = C.codec(topic)
    if isinstance(codec, C.JointStateAnyFrame):
        return {f: _Layout(topic, f) for f in codec.codecs}
    return {'': _Layout(topic)}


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
            rec = np.ascontiguousarray(r).view(lay.dtype)[:, 0]
            stamps[idx] = rec['sec'].astype(np.int64) * C.NS_PER_S + rec['nsec']
            for f in topic.fields:
                values[f][idx] = rec[f]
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
