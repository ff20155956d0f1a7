"""The Foxglove layout of a run (ros_ws/foxglove/imftc_layout.json), generated from the contract.

    python -m imftc_bringup.foxglove_layout [--out FILE] [--check]

Not in the paper. Message paths address JointState values by index (``/motor/state.position[4]``
is omega); the indices come from ``contract.Topic.fields``, so the layout cannot drift from the
codec: ``--check`` (and the unit test) fail if the shipped file differs from what this module
generates. The file is in the app's layout format ("Import from file..." in the layout menu):
``configById`` (one config per panel) and a ``layout`` tree of row/column splits. Times on the
x axes are simulation time: the servers log every message at its step's stamp.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

from imftc_common import contract as C

ROOT = pathlib.Path(os.environ.get('IMFTC_ROOT', pathlib.Path(__file__).resolve().parents[3]))
DEFAULT_OUT = ROOT / 'ros_ws' / 'foxglove' / 'imftc_layout.json'


def path(topic: C.Topic, field: str) -> str:
    """Foxglove message path of one contract value."""
    if topic.kind == 'joint_state':
        return f'{topic.name}.position[{topic.fields.index(field)}]'
    if topic.kind == 'vector3':
        return f'{topic.name}.vector.{"xyz"[topic.fields.index(field)]}'
    if topic.kind == 'wrench_torque_z':
        return f'{topic.name}.wrench.torque.z'
    raise KeyError(f'{topic.name}: no plottable field {field}')


def series(topic: C.Topic, field: str, label: str) -> dict:
    return {'value': path(topic, field), 'enabled': True, 'timestampMethod': 'receiveTime',
            'label': label}


def plot(title: str, *curves) -> dict:
    return {'paths': [series(*c) for c in curves], 'showXAxisLabels': True,
            'showYAxisLabels': True, 'showLegend': True, 'legendDisplay': 'floating',
            'showPlotValuesInLegend': True, 'isSynced': True, 'xAxisVal': 'timestamp',
            'sidebarDimension': 240, 'foxglovePanelTitle': title}


def panels() -> dict:
    """configById: the panels of the layout, in reading order."""
    M, E, R, I = C.MOTOR_STATE, C.ESTIMATE, C.REFERENCE, C.CURRENT_MEASURED
    return {
        'Plot!speed': plot('Rotor speed [rad/s]: reference, true, estimated',
                           (R, 'omega_ref', 'omega_ref'), (M, 'omega', 'omega (true)'),
                           (E, 'omega', 'omega (estimated)')),
        'Plot!flux': plot('Rotor flux [Wb]: reference, true, estimated',
                          (R, 'phi_ref', 'phi_ref'),
                          (M, 'phi_r_alpha', 'phi_r_alpha (true)'),
                          (M, 'phi_r_beta', 'phi_r_beta (true)'),
                          (E, 'phi_r_alpha', 'phi_r_alpha (estimated)'),
                          (E, 'phi_r_beta', 'phi_r_beta (estimated)')),
        'Plot!currents': plot('Stator current [A]: measured vs true',
                              (I, 'i_alpha', 'i_alpha (measured)'),
                              (I, 'i_beta', 'i_beta (measured)'),
                              (M, 'i_s_alpha', 'i_s_alpha (true)'),
                              (M, 'i_s_beta', 'i_s_beta (true)')),
        'Plot!voltage': plot('Stator voltage [V]', (C.VOLTAGE, 'u_alpha', 'u_alpha'),
                             (C.VOLTAGE, 'u_beta', 'u_beta'),
                             (C.FTC, 'u_ad_alpha', 'u_ad_alpha (FTC, eq. 43)'),
                             (C.FTC, 'u_ad_beta', 'u_ad_beta (FTC, eq. 43)')),
        'Plot!ftc': plot('FTC: residual (eq. 39), detection, sensor-fault estimate vs truth [A]',
                         (C.FTC, 'residual', 'residual'), (C.FTC, 'detected', 'detected'),
                         (C.FTC, 'f_hat_alpha', 'f_hat_alpha'),
                         (C.FTC, 'f_hat_beta', 'f_hat_beta'),
                         (C.FAULT_TRUTH, 'e_alpha', 'e_alpha (injected)'),
                         (C.FAULT_TRUTH, 'e_beta', 'e_beta (injected)')),
        'Plot!vehicle': plot('Vehicle speed [m/s] and load torque [N.m]',
                             (C.EV_STATE, 'V_v', 'V_v'),
                             (C.LOAD_TORQUE, 'T_L', 'T_L (at the shaft)')),
        'StateTransitions!observer': {
            'paths': [{'value': f'{E.name}.header.frame_id', 'timestampMethod': 'receiveTime',
                       'label': 'active observer'}],
            'isSynced': True, 'foxglovePanelTitle': 'Active observer (estimate frame_id)'},
        'Parameters!scenario': {'foxglovePanelTitle': 'Run: scenario (imftc/scenario_yaml)'},
    }


def layout() -> dict:
    cfg = panels()
    ids = list(cfg)
    left, right = ids[:4], ids[4:]
    return {'configById': cfg, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1},
            'layout': {'direction': 'row', 'first': _column(left), 'second': _column(right),
                       'splitPercentage': 55}}


def _column(ids):
    """A column of panels: the app's layout tree is binary, so nested column splits with
    proportions that give each panel the same height."""
    if len(ids) == 1:
        return ids[0]
    half = (len(ids) + 1) // 2
    return {'direction': 'column', 'first': _column(ids[:half]), 'second': _column(ids[half:]),
            'splitPercentage': 100 * half / len(ids)}


def text() -> str:
    return json.dumps(layout(), indent=2) + '\n'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='foxglove_layout', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default=str(DEFAULT_OUT))
    ap.add_argument('--check', action='store_true', help='fail if --out differs')
    a = ap.parse_args(argv)
    out = pathlib.Path(a.out)
    if a.check:
        if not out.is_file() or out.read_text() != text():
            print(f'foxglove_layout: {out} is not the generated layout (regenerate it)',
                  file=sys.stderr)
            return 1
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text())
    print(f'foxglove_layout: wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
