"""Reads follow the contract's field NAMES, not positions (issue 11 item 2).

The proof: a copy of the contract with the fields of every topic reversed is installed, the
stages, the simulator and the report are re-imported against it, and a closed-loop run must give
the same value for every (topic, field name) as with the real contract, through the in-memory
values and through a bag decoded by the report. A stage that read `ftc_prev[4]` or a report that
decoded by position would feed another signal under the reversed order and differ.
"""
from __future__ import annotations

import dataclasses
import importlib
import os

import numpy as np
import pytest

from imftc_common import contract as C
from imftc_bringup.scenario import load

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENARIO = os.path.join(ROOT, 'ros_ws', 'scenarios', 'smoke.yaml')   # fault at 0.7 s
# modules that bind contract field positions at import time
DEPENDENTS = ('imftc_plant.stages', 'imftc_ev.stages', 'imftc_observers.stages',
              'imftc_control.stages', 'imftc_bringup.sim', 'imftc_bringup.reporting.decode',
              'imftc_bringup.report')


def _reload_dependents():
    mods = [importlib.import_module(m) for m in DEPENDENTS]
    for m in mods:
        importlib.reload(m)
    return {m.__name__: m for m in mods}


@pytest.fixture
def reversed_contract(monkeypatch):
    """Every topic's fields reversed (a permutation no code could match by luck)."""
    topics = {name: t for name, t in vars(C).items() if isinstance(t, C.Topic)}
    new = {name: dataclasses.replace(t, fields=tuple(reversed(t.fields)))
           for name, t in topics.items()}
    for name, t in new.items():
        monkeypatch.setattr(C, name, t)
    monkeypatch.setattr(C, 'ALL_TOPICS', tuple(new[n] for n in (
        'CLOCK', 'MOTOR_STATE', 'CURRENT_MEASURED', 'FAULT_TRUTH', 'ESTIMATE', 'VOLTAGE', 'FTC',
        'REFERENCE', 'LOAD_TORQUE', 'EV_STATE')))
    monkeypatch.setattr(C, 'BY_NAME', {t.name: t for t in C.ALL_TOPICS})
    yield _reload_dependents()
    monkeypatch.undo()
    _reload_dependents()


def _named_run(sim, scn, observer, sink=None):
    """{(topic, field): array over the steps} of a closed-loop run, keyed by field NAME."""
    rows = {}

    def tap(k, values):
        for t in C.ALL_TOPICS:
            if t is not C.CLOCK:
                rows.setdefault(t.name, []).append(C.BY_NAME[t.name].record._make(values[t.name]))
    sim.simulate(scn, observer, True, sink=sink, tap=tap)
    return {(topic, f): np.array([getattr(r, f) for r in recs])
            for topic, recs in rows.items() for f in recs[0]._fields}


def _bag_run(sim, report, scn, observer, path):
    from imftc_common.bag import BagWriter
    from imftc_common.steps import StepWriter
    with BagWriter(path, overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)
        values = _named_run(sim, scn, observer, sink=sw.add_step)
    return values, report.load_run(path)


def _check_same(ref, got):
    assert set(ref) == set(got)
    for key in ref:
        # bitwise: the same arithmetic on the same inputs, only the transport order differs
        np.testing.assert_array_equal(got[key], ref[key], err_msg=str(key))


@pytest.mark.parametrize('observer', ['lo', 'ekf'])
def test_reversed_fields_feed_the_same_signals(observer, tmp_path, request):
    scn = load(SCENARIO)
    import imftc_bringup.report as report
    import imftc_bringup.sim as sim
    ref_values, ref_run = _bag_run(sim, report, scn, observer, str(tmp_path / 'ref.mcap'))
    mods = request.getfixturevalue('reversed_contract')
    assert C.FTC.fields[0] == 'f4_hz'          # the reversed contract is the one in use
    values, run = _bag_run(mods['imftc_bringup.sim'], mods['imftc_bringup.report'], scn, observer,
                           str(tmp_path / 'rev.mcap'))
    _check_same(ref_values, values)
    # the report decodes the reversed bag into the same signals
    for k in ref_run:
        if k != 'meta':
            np.testing.assert_array_equal(run[k], ref_run[k], err_msg=k)
    # the run is not trivial: the speed ramps up (to 30 rad/s), the FTC detects the fault
    # (the signals that cross stages by name: ftc -> observer, estimate -> controller)
    assert np.ptp(ref_values[('/motor/state', 'omega')]) > 10.0
    assert ref_values[('/control/ftc', 'detected')].max() == 1.0
    # the bytes do differ (the order on the wire is the contract's)
    assert (tmp_path / 'ref.mcap').read_bytes() != (tmp_path / 'rev.mcap').read_bytes()


def test_record_index_and_converters():
    F = C.FTC
    vals = tuple(float(i) for i in range(len(F.fields)))
    rec = F.record._make(vals)
    for i, name in enumerate(F.fields):
        assert getattr(F.idx, name) == i and getattr(rec, name) == vals[i]
    est = vals[:len(C.ESTIMATE.fields)]
    assert C.ESTIMATE.put(*C.ESTIMATE.fields)(est) is est     # the identity: free
    flipped = C.VOLTAGE.put('u_beta', 'u_alpha', 'unused')((2.0, 1.0, 0.0))
    assert C.VOLTAGE.record._make(flipped).u_alpha == 1.0
    assert C.ESTIMATE.take('omega', 'i_s_alpha')(tuple(range(7))) == (4, 0)
    assert C.ESTIMATE.take('omega')(tuple(range(7))) == (4,)
    with pytest.raises(ValueError, match='/control/voltage'):
        C.VOLTAGE.put('u_alpha', 'u_beta')
    with pytest.raises(ValueError, match=r"^/observer/estimate: no field\(s\) \['speed'\]"):
        C.ESTIMATE.take('omega', 'speed')


def test_payload_dtype_reads_encoded_values():
    for t in C.ALL_TOPICS:
        frames = C.codec(t).codecs if isinstance(C.codec(t), C.JointStateAnyFrame) else ('',)
        for frame in frames:
            enc = C.codec(t).encoder(frame) if frame else C.codec(t)
            vals = tuple(0.5 + i for i in range(len(t.fields)))
            stamp = 3 * C.NS_PER_S + 250
            blob = enc.encode(stamp, vals)
            rec = np.frombuffer(blob, C.payload_dtype(t, frame))[0]
            assert int(rec['sec']) * C.NS_PER_S + int(rec['nsec']) == stamp
            for name in C.payload_dtype(t, frame).names[2:]:
                assert rec[name] == vals[t.fields.index(name)], (t.name, name)
            pos, const = C.constant_bytes(t, frame)
            assert (np.frombuffer(blob, np.uint8)[pos] == const).all()
