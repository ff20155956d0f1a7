"""Comparison report (imftc_bringup.report): decoding, metrics, error handling, figures.

The bags are made in-process with the monolithic simulator on ros_ws/scenarios/smoke.yaml (1 s,
harmonic sensor fault at 0.7 s), written exactly as `sim.py main()` writes them (StepWriter into
a BagWriter).  The sink also decodes every payload message by message with the contract codec,
which gives an independent reference for the report's vectorised decoder and its metrics.
"""
import json
import math
import os
import pathlib
import struct
import sys

import pytest

if not os.environ.get('AMENT_PREFIX_PATH') and os.path.isdir(
        os.path.join(sys.prefix, 'share', 'ament_index')):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix  # the venv is the ament prefix here

np = pytest.importorskip('numpy')
pytest.importorskip('matplotlib')
pytest.importorskip('mcap')

from imftc_bringup import report as R  # noqa: E402
from imftc_bringup.sim import simulate  # noqa: E402
from imftc_common import contract as C  # noqa: E402
from imftc_common.bag import BagWriter  # noqa: E402
from imftc_bringup.scenario import load  # noqa: E402
from imftc_common.steps import StepWriter  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
SMOKE = ROOT / 'ros_ws' / 'scenarios' / 'smoke.yaml'
T_FAULT = 0.7          # smoke.yaml: harmonic sensor fault start
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _make_bag(path, observer, ftc=True, topics=None, corrupt=None):
    """Simulate smoke.yaml into `path`; returns {topic: (stamps, values array)} decoded per
    message with the contract codec (the independent reference).

    topics: record only these topic names (missing-topic tests); corrupt(k, payloads) may
    return modified payloads (NaN injection)."""
    scn = load(str(SMOKE))
    decoders = {t.name: C.codec(t) for t in C.ALL_TOPICS}
    ref = {t.name: ([], []) for t in C.ALL_TOPICS}
    with BagWriter(str(path), overwrite=True) as w:
        if topics is None:
            sw = StepWriter(w, scn.run.Ts_ns)

            def write(k, payloads):
                sw.add_step(k, payloads)
        else:
            for t in C.ALL_TOPICS:
                if t.name in topics:
                    w.add_topic(t.name, t.type_name)

            def write(k, payloads):
                for t, p in zip(C.ALL_TOPICS, payloads):
                    if t.name in topics:
                        w.write(t.name, k * scn.run.Ts_ns, p)

        def sink(k, payloads):
            if corrupt is not None:
                payloads = corrupt(k, payloads)
            write(k, payloads)
            for t, p in zip(C.ALL_TOPICS, payloads):
                out = decoders[t.name].decode(p)
                ref[t.name][0].append(out[0])
                ref[t.name][1].append(out[1])

        simulate(scn, observer, ftc, sink=sink)
    return {k: (np.array(s, dtype=np.int64), np.array(v, dtype=float)) for k, (s, v) in
            ref.items()}


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('bags')
    out = {}
    for obs in ('lo', 'ekf'):
        p = d / f'smoke_{obs}.mcap'
        out[obs] = (p, _make_bag(p, obs))
    return out


def _col(ref, topic, field):
    return ref[topic.name][1][:, topic.fields.index(field)]


def test_load_run_equals_per_message_codec_decode(bags):
    # Exact: both paths read the same IEEE doubles out of the same bytes.
    path, ref = bags['ekf']
    run = R.load_run(path)
    assert run['meta']['observer'] == 'ekf' and run['meta']['ftc'] is True
    assert run['meta']['label'] == 'smoke_ekf'
    n = len(ref['/clock'][0])
    assert all(len(v) == n for k, v in run.items() if k != 'meta')
    np.testing.assert_array_equal(run['t'], ref['/motor/state'][0] / 1e9)
    checks = {'omega': (C.MOTOR_STATE, 'omega'), 'omega_hat': (C.ESTIMATE, 'omega'),
              'omega_ref': (C.REFERENCE, 'omega_ref'), 'i_meas_alpha': (C.CURRENT_MEASURED,
                                                                        'i_alpha'),
              'i_hat_beta': (C.ESTIMATE, 'i_s_beta'), 'residual': (C.FTC, 'residual'),
              'detected': (C.FTC, 'detected'), 'f_hat_alpha': (C.FTC, 'f_hat_alpha'),
              'e_beta': (C.FAULT_TRUTH, 'e_beta'), 'V_v': (C.EV_STATE, 'V_v'),
              'T_L': (C.LOAD_TORQUE, 'T_L'), 'Rs': (C.MOTOR_STATE, 'Rs'),
              'u_alpha': (C.VOLTAGE, 'u_alpha')}
    for key, (topic, field) in checks.items():
        np.testing.assert_array_equal(run[key], _col(ref, topic, field), err_msg=key)
    phi = np.hypot(_col(ref, C.MOTOR_STATE, 'phi_r_alpha'), _col(ref, C.MOTOR_STATE,
                                                                 'phi_r_beta'))
    np.testing.assert_array_equal(run['phi'], phi)


def test_metrics_equal_independent_numpy(bags):
    path, ref = bags['lo']
    run = R.load_run(path)
    T_f = R.fault_onset(run)
    # the onset rule finds the first faulty sample (0.7 s is a multiple of Ts = 0.2 ms)
    assert T_f == pytest.approx(T_FAULT, abs=1e-9)
    m = R.compute_metrics(run, T_f)
    t = ref['/motor/state'][0] / 1e9
    w = _col(ref, C.MOTOR_STATE, 'omega')
    w_ref = _col(ref, C.REFERENCE, 'omega_ref')
    w_hat = _col(ref, C.ESTIMATE, 'omega')
    pre = (t >= 0.5) & (t < T_f)
    post = t >= T_f

    def rms(x):
        return math.sqrt(float(np.sum(x * x)) / len(x))

    # tolerances: only floating-point summation order differs (1e-12 relative)
    assert m['speed_track_rmse_pre'] == pytest.approx(rms((w_ref - w)[pre]), rel=1e-12)
    assert m['speed_track_rmse_post'] == pytest.approx(rms((w_ref - w)[post]), rel=1e-12)
    assert m['speed_est_rmse_post'] == pytest.approx(rms((w_hat - w)[post]), rel=1e-12)
    assert m['speed_est_pct_post'] == pytest.approx(
        100 * rms((w_hat - w)[post]) / np.abs(w_ref[post]).mean(), rel=1e-12)
    phi = np.hypot(_col(ref, C.MOTOR_STATE, 'phi_r_alpha'), _col(ref, C.MOTOR_STATE,
                                                                 'phi_r_beta'))
    phi_hat = np.hypot(_col(ref, C.ESTIMATE, 'phi_r_alpha'), _col(ref, C.ESTIMATE,
                                                                  'phi_r_beta'))
    assert m['flux_est_rmse_pre'] == pytest.approx(rms((phi_hat - phi)[pre]), rel=1e-12)
    phi_ref = _col(ref, C.REFERENCE, 'phi_ref')
    assert m['flux_track_rmse_post'] == pytest.approx(rms((phi_ref - phi)[post]), rel=1e-12)
    # no Rs change in smoke.yaml: that window is empty
    assert m['speed_track_rmse_param'] is None
    det = _col(ref, C.FTC, 'detected') > 0.5
    k = int(np.argmax(det))
    assert m['detection_delay'] == pytest.approx(t[k] - T_f, abs=1e-12)
    win = t >= T_f + 0.2
    fa, fb = _col(ref, C.FTC, 'f_hat_alpha'), _col(ref, C.FTC, 'f_hat_beta')
    ea, eb = _col(ref, C.FAULT_TRUTH, 'e_alpha'), _col(ref, C.FAULT_TRUTH, 'e_beta')
    num = rms(np.concatenate([(fa - ea)[win], (fb - eb)[win]]))
    den = rms(np.concatenate([ea[win], eb[win]]))
    assert m['recon_rel_error'] == pytest.approx(num / den, rel=1e-12)
    e = np.abs(w_ref - w)
    assert m['max_track_err_post'] == pytest.approx(e[post].max(), rel=1e-12)
    tol = np.maximum(0.01 * np.abs(w_ref), 0.5)
    bad = np.flatnonzero(post & (e >= tol))
    expect = 0.0 if len(bad) == 0 else (None if bad[-1] == len(t) - 1 else
                                        t[bad[-1] + 1] - T_f)
    assert m['recovery_time'] == (pytest.approx(expect, abs=1e-12) if expect is not None
                                  else None)


def test_detection_delay_smoke_positive_and_short(bags):
    # n_confirm = 5 samples at Ts = 0.2 ms: the delay must be > 0 and far below 50 ms
    for obs in ('lo', 'ekf'):
        run = R.load_run(bags[obs][0])
        m = R.compute_metrics(run, R.fault_onset(run))
        assert m['false_alarm'] is False
        assert 0.0 < m['detection_delay'] < 0.05, (obs, m['detection_delay'])


def test_fault_onset_rule_ignores_noise():
    # Gaussian noise of 0.02 A only: never an onset (8 sigma); a 0.3 A offset from 0.4 s: found.
    rng = np.random.default_rng(0)
    n = 20000
    t = np.arange(n) * 1e-4
    run = {'t': t, 'e_alpha': 0.02 * rng.standard_normal(n),
           'e_beta': 0.02 * rng.standard_normal(n), 'f_s1': np.zeros(n), 'f_s2': np.zeros(n)}
    assert R.fault_onset(run) is None
    run['e_alpha'] = run['e_alpha'] + 0.3 * (t >= 0.4)
    assert R.fault_onset(run) == pytest.approx(0.4, abs=1e-9)
    run['f_s2'] = np.where(t >= 0.25, 1.0, 0.0)       # dynamics fault wins (noise-free)
    assert R.fault_onset(run) == pytest.approx(0.25, abs=1e-9)


def test_missing_topic_exit_2_names_topic(tmp_path, capsys):
    p = tmp_path / 'no_ev.mcap'
    keep = {t.name for t in C.ALL_TOPICS} - {'/ev/state'}
    _make_bag(p, 'ekf', topics=keep)
    rc = R.main([str(p), '--out', str(tmp_path / 'out'), '--quiet'])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert '/ev/state' in err and str(p) in err and len(err.splitlines()) == 1


def test_missing_file_and_non_mcap_exit_2(tmp_path, capsys):
    rc = R.main([str(tmp_path / 'nope.mcap'), '--out', str(tmp_path / 'o'), '--quiet'])
    err = capsys.readouterr().err
    assert rc == 2 and 'nope.mcap' in err and 'no such file' in err
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag at all' * 10)
    rc = R.main([str(junk), '--out', str(tmp_path / 'o'), '--quiet'])
    err = capsys.readouterr().err
    assert rc == 2 and 'junk.mcap' in err and 'MCAP' in err


def test_report_writes_valid_figures_and_tables(bags, tmp_path):
    out = tmp_path / 'rep'
    rc = R.main([str(bags['lo'][0]), str(bags['ekf'][0]), '--out', str(out), '--labels',
                 'LO', 'EKF', '--threshold', '0.3', '--quiet'])
    assert rc == 0
    for name in ('fig_speed.png', 'fig_flux.png', 'fig_currents.png', 'fig_ev.png',
                 'fig_ftc.png'):
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC and data[12:16] == b'IHDR', name
        wpx, hpx = struct.unpack('>II', data[16:24])
        assert wpx >= 800 and hpx >= 500, name
        # non-trivial (plots with data compress to tens of kB; an empty canvas to a few kB)
        # and below the 1 MB budget
        assert 20_000 < len(data) < 1_000_000, (name, len(data))
    md = (out / 'report.md').read_text()
    assert '| LO |' in md and '| EKF |' in md and '## Comparison' in md
    doc = json.loads((out / 'metrics.json').read_text())
    assert [m['label'] for m in doc['metrics']] == ['LO', 'EKF']
    assert doc['metrics'][0]['observer'] == 'lo' and doc['metrics'][1]['observer'] == 'ekf'
    csv_lines = (out / 'metrics.csv').read_text().splitlines()
    assert len(csv_lines) == 3 and csv_lines[0].startswith('label,')


def test_comparison_consistent_with_numbers(bags, tmp_path):
    runs = [R.load_run(bags[o][0]) for o in ('lo', 'ekf')]
    metrics = [R.compute_metrics(r, R.fault_onset(r)) for r in runs]
    cmp_ = R.compare(metrics)
    assert cmp_['pairs'], 'one LO and one EKF run with the same FTC setting must be paired'
    by_obs = {m['observer']: m for m in metrics}
    for p in cmp_['pairs']:
        a, b = by_obs['lo'][p['metric']], by_obs['ekf'][p['metric']]
        if p['better'] == 'ekf':
            assert b < a
        elif p['better'] == 'lo':
            assert a < b
        else:
            assert abs(a - b) <= R.TIE_REL * max(abs(a), abs(b))
    for pm in cmp_['per_metric']:
        vals = {m['label']: R._rank_value(m, pm['metric']) for m in metrics}
        assert vals[pm['best_label']] == min(v for v in vals.values() if v is not None)
    # the overall sentence names the observer that wins more metrics
    wins = {'lo': 0, 'ekf': 0}
    for p in cmp_['pairs']:
        if p['better']:
            wins[p['better']] += 1
    lead = 'EKF' if wins['ekf'] > wins['lo'] else 'LO' if wins['lo'] > wins['ekf'] else \
        'neither observer'
    assert f'{lead} is better overall' in cmp_['text'][0]
    # the observers are named in the registry's order (C.OBSERVER_NAMES)
    assert f'EKF wins {wins["ekf"]}' in cmp_['text'][0]
    assert f'LO wins {wins["lo"]}' in cmp_['text'][0]


def test_comparison_synthetic_ratio():
    # hand-made metrics: EKF 4x better on speed estimation, LO 2x better on tracking
    base = dict(ftc=True, fault_time=1.0, false_alarm=False, max_track_err_post=1.0)
    lo = dict(base, label='a', observer='lo', speed_est_rmse_post=2.0,
              speed_track_rmse_post=0.5)
    ekf = dict(base, label='b', observer='ekf', speed_est_rmse_post=0.5,
               speed_track_rmse_post=1.0)
    c = R.compare([lo, ekf])
    p = {x['metric']: x for x in c['pairs']}
    assert p['speed_est_rmse_post']['better'] == 'ekf'
    assert p['speed_track_rmse_post']['better'] == 'lo'
    text = c['text'][0]
    assert 'speed-estimation RMSE after the fault: EKF (0.5 rad/s vs 2 rad/s, 4.00x)' in text
    assert 'speed-tracking RMSE after the fault: LO (0.5 rad/s vs 1 rad/s, 2.00x)' in text


def test_diverging_run_is_reported_not_a_crash(tmp_path):
    # NaN in the estimate from 0.8 s on (what a diverging observer looks like in a bag)
    est = C.codec(C.ESTIMATE).encoder('lo')
    k_nan = 4000   # 0.8 s at Ts = 0.2 ms

    def corrupt(k, payloads):
        if k >= k_nan:
            payloads = list(payloads)
            vals = [math.nan] * len(C.ESTIMATE.fields) if k > k_nan + 10 else \
                [1e200] * len(C.ESTIMATE.fields)
            payloads[C.ALL_TOPICS.index(C.ESTIMATE)] = est.encode(k * 200_000, vals)
        return payloads

    p = tmp_path / 'diverged.mcap'
    _make_bag(p, 'lo', corrupt=corrupt)
    out = tmp_path / 'rep'
    assert R.main([str(p), '--out', str(out), '--quiet']) == 0
    doc = json.loads((out / 'metrics.json').read_text())
    m = doc['metrics'][0]
    assert m['diverged_at'] == pytest.approx(0.8, abs=1e-9)
    assert m['speed_est_rmse_post'] in ('NaN', 'Infinity')
    assert 'diverges at t = 0.8000 s' in (out / 'report.md').read_text()
    for name in doc['figures']:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC


def _synthetic(n=2001, Ts=1e-3):
    """A healthy run dict (estimates = truth, flux at its reference, speed tracking)."""
    t = np.arange(n) * Ts
    one = np.ones(n)
    run = {'t': t, 'omega_ref': 50.0 * one, 'omega': 50.0 * one, 'omega_hat': 50.0 * one,
           'phi_ref': 0.8 * one, 'phi': 0.8 * one, 'phi_hat': 0.8 * one,
           'i_s_alpha': one, 'i_s_beta': one, 'i_hat_alpha': one, 'i_hat_beta': one,
           'meta': {'label': 'syn'}}
    return run


def test_divergence_judged_on_true_states_too():
    """Issue 8: an observer that agrees with a plant gone wrong is not a healthy drive. The
    true flux at 3x its reference (estimate still right) from 1.2 s is a true-state divergence
    the estimate check alone misses; a true speed 60 rad/s off its reference too."""
    run = _synthetic()
    assert R.divergence_times(run) == {'est': None, 'true': None}
    run['phi'] = np.where(run['t'] >= 1.2, 2.4, 0.8)
    dv = R.divergence_times(run)
    assert dv['est'] is None and dv['true'] == pytest.approx(1.2)
    assert R.divergence_time(run) == pytest.approx(1.2)
    run = _synthetic()
    run['omega'] = np.where(run['t'] >= 1.5, -10.0, 50.0)
    run['omega_hat'] = run['omega'].copy()
    assert R.divergence_times(run)['true'] == pytest.approx(1.5)
    assert R.flux_true_dev(_synthetic()) == 0.0


def test_fault_deviation_against_twin():
    """RMS(omega - omega_twin) over t >= T_f only: a common error (both runs 3 rad/s off
    the reference) cancels, a 2 rad/s sine after the fault gives sqrt(2) rad/s."""
    run, twin = _synthetic(), _synthetic()
    for r in (run, twin):
        r['omega'] = r['omega'] - 3.0
    t = run['t']
    run['omega'] = run['omega'] + np.where(t >= 1.0, 2.0 * np.sin(2 * np.pi * 10 * t), 0.0)
    rms, mx = R.fault_deviation(run, twin, 1.0)
    assert rms == pytest.approx(math.sqrt(2.0), rel=1e-2)
    assert mx == pytest.approx(2.0, rel=1e-3)
    assert R.fault_deviation(run, None, 1.0) == (None, None)
    # a twin sampled at other times is a ReportError naming the twin (a one-line CLI error)
    twin['t'] = twin['t'] + 1e-4
    twin['meta'] = dict(twin.get('meta') or {}, label='the_twin')
    # (matched by name: test_named_fields re-imports the reporting modules, so the class
    # object may be a newer one than R's)
    with pytest.raises(Exception, match='the_twin: the twin run has other sample times') as e:
        R.fault_deviation(run, twin, 1.0)
    assert type(e.value).__name__ == 'ReportError'


def _relabel(src, dst, frame):
    """A copy of bag `src` whose estimates name observer `frame` (what a bag of a new observer
    looks like to the report): the same values, re-encoded with that frame_id."""
    from imftc_common.bag import BagReader
    dec, enc = C.codec(C.ESTIMATE), C.codec(C.ESTIMATE).encoder(frame)
    scn = load(str(SMOKE))
    with BagReader(src) as r, BagWriter(str(dst), overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns)
        for name, _ty, stamp, data in r.messages():
            if name == C.ESTIMATE.name:
                s, vals, _frame = dec.decode(data)
                data = enc.encode(s, vals)
            sw.add(name, stamp, data)
        sw.flush_all()


def test_compare_any_number_of_runs_and_observers(bags, tmp_path, monkeypatch):
    # a third observer (registered: mras); the report takes the name from the bag
    assert 'mras' in C.OBSERVER_NAMES
    mras = tmp_path / 'smoke_mras.mcap'
    _relabel(bags['lo'][0], mras, 'mras')
    paths = [bags['lo'][0], bags['lo'][0], bags['ekf'][0], mras]     # two LO runs
    runs, metrics, cmp_ = R.run_report([str(p) for p in paths], str(tmp_path / 'rep'),
                                       labels=['lo_a', 'lo_b', 'ekf', 'mras'])
    assert [r['meta']['observer'] for r in runs] == ['lo', 'lo', 'ekf', 'mras']
    pairs = {}
    for p in cmp_['pairs']:
        obs = tuple(k for k in p if k not in ('setting', 'metric', 'better') and
                    not k.endswith('_label'))
        pairs.setdefault((obs, p[f'{obs[0]}_label'], p[f'{obs[1]}_label']), []).append(p)
    # every run of one observer against every run of each other one, registry order
    rank = C.OBSERVER_NAMES.index
    want = []
    for (o1, l1), (o2, l2) in [(('lo', 'lo_a'), ('ekf', 'ekf')), (('lo', 'lo_b'), ('ekf', 'ekf')),
                               (('lo', 'lo_a'), ('mras', 'mras')),
                               (('lo', 'lo_b'), ('mras', 'mras')),
                               (('ekf', 'ekf'), ('mras', 'mras'))]:
        if rank(o2) < rank(o1):
            (o1, l1), (o2, l2) = (o2, l2), (o1, l1)
        want.append(((o1, o2), l1, l2))
    assert sorted(pairs) == sorted(want)
    by_label = {m['label']: m for m in metrics}
    for (oa, ob), la, lb in pairs:
        for p in pairs[((oa, ob), la, lb)]:
            a, b = by_label[la][p['metric']], by_label[lb][p['metric']]
            assert p[oa] == R._rank_value(by_label[la], p['metric'])
            if p['better'] == ob:
                assert b < a
            elif p['better'] == oa:
                assert a < b
            else:
                assert a == b or abs(a - b) <= R.TIE_REL * max(abs(a), abs(b))
    # the relabelled LO run has LO's numbers: every metric a tie against LO
    assert all(p['better'] is None for p in pairs[(('lo', 'mras'), 'lo_a', 'mras')])
    text = ' '.join(cmp_['text'])
    assert 'With FTC on (lo_a vs mras): neither observer is better overall' in text
    assert 'MRAS wins 0' in text and 'LO wins 0' in text
    assert 'With FTC on (ekf vs mras)' in text and 'With FTC on (ekf vs lo_b)' in text
    md = (tmp_path / 'rep' / 'report.md').read_text()
    assert '| mras | `smoke_mras.mcap` | mras | on |' in md
