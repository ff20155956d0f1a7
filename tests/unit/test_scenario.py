"""Scenario files (imftc_common.scenario): every shipped scenario loads; every kind of bad input
gives a ScenarioError whose ONE-LINE message names the file and the offending key.

Not physics: the checks are exact (message text), no tolerances.
"""
import math
import pathlib

import pytest
import yaml

from imftc_bringup.scenario import ScenarioError, load, parse

SCENARIOS = pathlib.Path(__file__).resolve().parents[2] / 'ros_ws' / 'scenarios'
ALL = sorted(SCENARIOS.glob('*.yaml'))
BASE = {'scenario': {'name': 'case', 'duration': 1.0, 'Ts': 2.0e-4}}


def test_there_are_scenarios():
    names = {p.stem for p in ALL}
    assert {'paper', 'paper_dynamics_fault', 'dol_start', 'smoke'} <= names


@pytest.mark.parametrize('path', ALL, ids=[p.name for p in ALL])
def test_every_scenario_loads(path):
    scn = load(path)
    assert scn.run.name == path.stem
    assert scn.run.n_steps * scn.run.Ts == pytest.approx(scn.run.duration)
    assert scn.run.Ts_ns * 1e-9 == pytest.approx(scn.run.Ts, rel=1e-12)
    scn.drive_model.validate()
    assert scn.raw == yaml.safe_load(path.read_text())
    # the same data through parse() gives the same scenario
    assert parse(yaml.safe_load(path.read_text()), str(path)) == scn


def test_paper_scenario_values():
    """paper.yaml is the paper's section 6 scenario (values taken from the paper)."""
    scn = load(SCENARIOS / 'paper.yaml')
    assert scn.run.duration == 20.0 and scn.run.Ts == 2e-4
    assert (scn.parameter_change.start, scn.parameter_change.end) == (14.0, 16.0)
    assert (scn.parameter_change.Rs_factor, scn.parameter_change.Rr_factor) == (1.5, 1.5)
    assert scn.parameter_change.factors(15.0) == (1.5, 1.5)
    assert scn.parameter_change.factors(16.0) == (1.0, 1.0)
    assert [f.start for f in scn.sensor_faults if f.type == 'harmonic'] == [12.0]
    assert scn.controller_mode == 'iolc' and scn.ftc.enabled


def _write(tmp_path, data, name='case.yaml'):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def _merge(**sections):
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    for k, v in sections.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k].update(v)
        else:
            d[k] = v
    return d


def _error(path):
    with pytest.raises(ScenarioError) as e:
        load(path)
    msg = str(e.value)
    assert '\n' not in msg, msg
    assert isinstance(e.value, ValueError)
    return msg


def test_base_case_is_valid(tmp_path):
    scn = load(_write(tmp_path, BASE))
    assert scn.run.n_steps == 5000


CASES = [
    # (id, data, expected text after '<file>: ')
    ('unknown key', _merge(motor={'Rx': 1.0}), 'motor.Rx: unknown key'),
    ('unknown scenario key', _merge(scenario={'Tss': 1e-4}), 'scenario.Tss: unknown key'),
    ('unknown key ftc', _merge(ftc={'treshold': 0.3}), 'ftc.treshold: unknown key'),
    ('unknown fault key', _merge(faults={'actuator': []}), 'faults.actuator: unknown key'),
    ('unknown controller key', _merge(controller={'pid': {}}), 'controller.pid: unknown key'),
    ('wrong type str for float', _merge(scenario={'Ts': 'fast'}),
     'scenario.Ts: expected a number'),
    ('wrong type float for int', _merge(scenario={'n_sub': 2.5}),
     'scenario.n_sub: expected an integer'),
    ('wrong type bool for float', _merge(motor={'Rs': True}), 'motor.Rs: expected a number'),
    ('wrong type str for bool', _merge(ftc={'enabled': 'yes'}),
     'ftc.enabled: expected true/false'),
    ('wrong type section', _merge(motor=[1, 2]), 'motor: expected a mapping'),
    ('wrong type list', _merge(ftc={'frequencies_hz': 15.0}),
     'ftc.frequencies_hz: expected a list'),
    ('negative inductance Ls', _merge(motor={'Ls': -0.5}), 'motor.Ls: must be a finite number > 0'),
    ('negative inductance Lm', _merge(motor={'Lm': -0.4}), 'motor.Lm: must be a finite number > 0'),
    ('Lm^2 > Ls*Lr', _merge(motor={'Lm': 0.47}), 'motor.Lm: Lm^2 must be < Ls*Lr'),
    ('Lm^2 == Ls*Lr', _merge(motor={'Ls': 0.4, 'Lr': 0.4, 'Lm': 0.4}),
     'motor.Lm: Lm^2 must be < Ls*Lr'),
    ('Ts zero', _merge(scenario={'Ts': 0.0}), 'scenario.Ts: must be > 0'),
    ('Ts negative', _merge(scenario={'Ts': -1e-4}), 'scenario.Ts: must be > 0'),
    ('Ts not integer ns', _merge(scenario={'Ts': 1.0000005e-4}),
     'scenario.Ts: must be a whole number of nanoseconds'),
    ('Ts too long', _merge(scenario={'Ts': 2e-3}), 'scenario.Ts:'),
    ('duration negative', _merge(scenario={'duration': -1.0}), 'scenario.duration: must be > 0'),
    ('NaN', _merge(motor={'J': float('nan')}), 'motor.J: NaN is not allowed'),
    ('unknown section', _merge(motors={'Rs': 1.0}), 'motors: unknown section'),
    ('missing scenario section', {'motor': {'Rs': 1.0}}, 'scenario: missing section'),
    ('top level not a mapping', '- 1\n- 2\n', 'top level: expected a mapping'),
    ('unknown sensor fault type',
     _merge(faults={'sensor': [{'type': 'spike', 'channel': 'a', 'start': 1.0}]}),
     "faults.sensor[0].type: unknown sensor fault type 'spike'"),
    ('unknown dynamics fault type',
     _merge(faults={'dynamics': [{'type': 'step', 'start': 1.0,
                                  'components': [{'frequency_hz': 15.0, 'amplitude': 1.0}]}]}),
     "faults.dynamics[0].type: unknown dynamics fault type 'step'"),
    ('sensor fault missing key', _merge(faults={'sensor': [{'type': 'noise', 'channel': 'a'}]}),
     'faults.sensor[0].start: missing required key'),
    ('unknown observer section', _merge(observers={'smo': {'k': 2.0}}),
     "observers.smo: unknown observer"),
    ('unknown observer key', _merge(observers={'ekf': {'Q': [1, 2]}}),
     'observers.ekf.Q: unknown key'),
    ('bad observer value', _merge(observers={'ekf': {'r': [1e-3, -1e-3]}}),
     'observers.ekf.r: element 1 must be > 0'),
    ('bad lo value', _merge(observers={'lo': {'k': -2.0}}), 'observers.lo.k:'),
    ('unknown controller mode', _merge(controller={'mode': 'vector'}),
     "controller.mode: expected 'iolc' or 'open_loop'"),
    ('unknown ftc class', _merge(ftc={'fault_class': 'actuator'}), 'ftc.fault_class:'),
    ('load model', _merge(load={'model': 'trailer'}), "load.model: expected 'vehicle'"),
    ('parameter change order', _merge(parameter_change={'start': 5.0, 'end': 4.0}),
     'parameter_change.end: must be >= start'),
]


@pytest.mark.parametrize('data, expected', [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_scenarios_name_file_and_key(tmp_path, data, expected):
    msg = _error(_write(tmp_path, data, 'bad_case.yaml'))
    assert msg.startswith(f'bad_case.yaml: {expected}'), msg


def test_bad_yaml_names_file_and_line(tmp_path):
    p = _write(tmp_path, 'scenario: {name: x, duration: 1.0\nmotor: {Rs: 1}\n', 'broken.yaml')
    msg = _error(p)
    assert msg.startswith('broken.yaml: not valid YAML at line '), msg


def test_bad_yaml_tab_indent(tmp_path):
    p = _write(tmp_path, 'scenario:\n\tduration: 1.0\n', 'tabs.yaml')
    msg = _error(p)
    assert msg.startswith('tabs.yaml: not valid YAML'), msg


def test_missing_file_names_the_path(tmp_path):
    p = tmp_path / 'nope' / 'missing.yaml'
    msg = _error(p)
    assert msg == f'{p}: scenario file not found'


def test_directory_is_not_a_scenario(tmp_path):
    msg = _error(tmp_path)
    assert msg.startswith(f'{tmp_path}: scenario file not found')


def test_parse_names_the_given_path():
    with pytest.raises(ScenarioError, match=r'^x\.yaml: motor\.Ls: '):
        parse(_merge(motor={'Ls': -1.0}), '/some/dir/x.yaml')


def test_ts_exactly_representable_values_pass(tmp_path):
    """1e-4 and 5e-5 are not exact binary floats but are whole numbers of ns: accepted."""
    for Ts in (1e-4, 5e-5, 2.5e-4, 1e-6):
        scn = load(_write(tmp_path, _merge(scenario={'Ts': Ts, 'duration': 0.01})))
        assert scn.run.Ts_ns == round(Ts * 1e9)
    assert math.isclose(load(_write(tmp_path, _merge(scenario={'Ts': 1e-4}))).run.Ts, 1e-4)


@pytest.mark.parametrize('ftc, fault, key', [
    ({'frequencies_hz': 'auto', 'max_tones': 0}, None, 'ftc.max_tones'),
    ({'threshold': 0.0}, None, 'ftc.threshold'),
    ({}, {'type': 'offset', 'channel': 'd', 'start': 1.0, 'bias': 0.1}, 'channel'),
])
def test_bad_ftc_configuration_is_one_line_naming_the_key(ftc, fault, key):
    """Issue 8: auto with 0 tones, a phase that does not exist, a threshold <= 0."""
    raw = yaml.safe_load((pathlib.Path(__file__).resolve().parents[2] / 'ros_ws' / 'scenarios'
                          / 'paper.yaml').read_text())
    raw['ftc'].update(ftc)
    if fault:
        raw['faults']['sensor'].append(fault)
    with pytest.raises(ScenarioError) as e:
        parse(raw, 'paper.yaml')
    msg = str(e.value)
    assert '\n' not in msg and key in msg and msg.startswith('paper.yaml: ')
