"""Scenario files (ros_ws/scenarios/*.yaml): schema, validation and the objects they configure.

A scenario is the single source of truth of a run: the monolithic simulator and every graph node
load the same file and build their core objects from it, so they cannot disagree. Unknown keys,
wrong types and impossible values raise ``ScenarioError`` with a one-line message that names the
offending key, e.g. ``paper.yaml: motor.Lm: Lm^2 must be < Ls*Lr ...``.

Sections (all but ``scenario`` optional, defaults are the paper's):
  scenario:          name, duration [s], Ts [s], n_sub, seed
  motor:             imftc_plant.motor.MotorParams (the TRUE plant; paper Table 2)
  parameter_change:  start, end [s], Rs_factor, Rr_factor (paper: +50 % between 14 s and 16 s)
  load:              model: vehicle | constant; torque [N.m] (constant model)
  vehicle:           imftc_ev.vehicle.VehicleParams
  reference:         imftc_ev.driver.ReferenceParams
  faults:            sensor: [...], dynamics: [...] (imftc_plant.faults)
  controller:        mode: iolc | open_loop; iolc: IOLCParams; open_loop: amplitude, frequency_hz
  observers:         lo: LOParams, ekf: EKFParams
  ftc:               imftc_control.ftc.FTCParams
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
import typing
from dataclasses import dataclass, field

from imftc_common.checks import is_finite_number

NS_PER_S = 1_000_000_000


class ScenarioError(ValueError):
    """A scenario file that cannot be used; str() is one line naming file and key."""


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _coerce(value, default, key: str):
    """Check `value` against the type of the dataclass default; returns the coerced value."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f'{key}: expected true/false, got {value!r}')
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise ValueError(f'{key}: expected an integer, got {value!r}')
        return value
    if isinstance(default, float):
        if not _is_number(value):
            raise ValueError(f'{key}: expected a number, got {value!r}')
        value = float(value)
        if math.isnan(value):
            raise ValueError(f'{key}: NaN is not allowed')
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f'{key}: expected a string, got {value!r}')
        return value
    if isinstance(default, tuple):
        if value == 'auto':
            return value          # a list that is identified online (ftc.frequencies_hz)
        if not isinstance(value, (list, tuple)):
            raise ValueError(f'{key}: expected a list, got {value!r}')
        if default and all(_is_number(d) for d in default) or not default:
            out = []
            for i, v in enumerate(value):
                if isinstance(v, (list, tuple)):
                    if not all(_is_number(e) for e in v):
                        raise ValueError(f'{key}[{i}]: expected numbers, got {v!r}')
                    out.append(tuple(float(e) for e in v))
                elif _is_number(v):
                    out.append(float(v))
                else:
                    raise ValueError(f'{key}[{i}]: expected a number, got {v!r}')
            return tuple(out)
        return tuple(value)
    return value


def build(cls, data, prefix: str):
    """Build frozen dataclass `cls` from a mapping: unknown keys and wrong types name the key."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f'{prefix}: expected a mapping, got {type(data).__name__}')
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in fields:
            raise ValueError(f'{prefix}.{k}: unknown key (allowed: {", ".join(fields)})')
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = None
        kwargs[name] = _coerce(data[name], default, f'{prefix}.{name}') if default is not None \
            else data[name]
    obj = cls(**kwargs)
    if hasattr(obj, 'validate'):
        obj.validate(prefix)
    return obj


@dataclass(frozen=True)
class RunParams:
    """Section ``scenario``."""

    name: str = 'unnamed'
    duration: float = 2.0
    Ts: float = 2.0e-4
    n_sub: int = 2
    seed: int = 1

    def validate(self, prefix: str = 'scenario') -> None:
        if not (is_finite_number(self.Ts) and self.Ts > 0):
            raise ValueError(f'{prefix}.Ts: must be > 0, got {self.Ts!r}')
        ns = self.Ts * NS_PER_S
        if abs(ns - round(ns)) > 1e-6 or round(ns) < 1000:
            raise ValueError(f'{prefix}.Ts: must be a whole number of nanoseconds >= 1 us, '
                             f'got {self.Ts!r}')
        if self.Ts > 1e-3:
            raise ValueError(f'{prefix}.Ts: {self.Ts} s is too long for a drive (max 1 ms)')
        if not (is_finite_number(self.duration) and self.duration > 0):
            raise ValueError(f'{prefix}.duration: must be > 0, got {self.duration!r}')
        if self.duration / self.Ts > 5e6:
            raise ValueError(f'{prefix}.duration: more than 5e6 steps')
        if self.n_sub < 1:
            raise ValueError(f'{prefix}.n_sub: must be >= 1, got {self.n_sub!r}')
        if self.seed < 0:
            raise ValueError(f'{prefix}.seed: must be >= 0')

    @property
    def Ts_ns(self) -> int:
        return int(round(self.Ts * NS_PER_S))

    @property
    def n_steps(self) -> int:
        """Number of control periods; states are published for k = 0..n_steps."""
        return int(round(self.duration / self.Ts))


@dataclass(frozen=True)
class ParameterChange:
    """Section ``parameter_change``: Rs, Rr scaled by the factors for start <= t < end."""

    start: float = math.inf
    end: float = math.inf
    Rs_factor: float = 1.0
    Rr_factor: float = 1.0

    def validate(self, prefix: str = 'parameter_change') -> None:
        if self.end < self.start:
            raise ValueError(f'{prefix}.end: must be >= start')
        for k in ('Rs_factor', 'Rr_factor'):
            v = getattr(self, k)
            if not (is_finite_number(v) and v > 0):
                raise ValueError(f'{prefix}.{k}: must be > 0, got {v!r}')

    def factors(self, t: float):
        if self.start <= t < self.end:
            return self.Rs_factor, self.Rr_factor
        return 1.0, 1.0


@dataclass(frozen=True)
class LoadParams:
    """Section ``load``: the vehicle (eq. 12-18) or a constant torque (e.g. 0 for DOL)."""

    model: str = 'vehicle'
    torque: float = 0.0

    def validate(self, prefix: str = 'load') -> None:
        if self.model not in ('vehicle', 'constant'):
            raise ValueError(f"{prefix}.model: expected 'vehicle' or 'constant', "
                             f'got {self.model!r}')
        if not is_finite_number(self.torque):
            raise ValueError(f'{prefix}.torque: must be finite')


@dataclass(frozen=True)
class OpenLoopParams:
    """``controller.open_loop``: balanced voltage u = A (cos wt, sin wt) (DOL start)."""

    amplitude: float = 311.0
    frequency_hz: float = 50.0

    def validate(self, prefix: str = 'controller.open_loop') -> None:
        if not (is_finite_number(self.amplitude) and self.amplitude >= 0):
            raise ValueError(f'{prefix}.amplitude: must be >= 0')
        if not (is_finite_number(self.frequency_hz) and self.frequency_hz >= 0):
            raise ValueError(f'{prefix}.frequency_hz: must be >= 0')


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; build the core objects with the helpers in imftc_bringup."""

    path: str
    run: RunParams
    motor: typing.Any
    parameter_change: ParameterChange
    load: LoadParams
    vehicle: typing.Any
    reference: typing.Any
    sensor_faults: tuple
    dynamics_faults: tuple
    controller_mode: str
    iolc: typing.Any
    open_loop: OpenLoopParams
    lo: typing.Any
    ekf: typing.Any
    ftc: typing.Any
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def drive_model(self):
        """Motor parameters of the whole drive train: the wheel inertia referred to the shaft
        (J_w/G^2) is added to the motor's J when the vehicle is the load. The plant, the
        observers and the controller all use this J; only Rs/Rr change without them knowing."""
        if self.load.model != 'vehicle':
            return self.motor
        from imftc_ev.vehicle import shaft_inertia
        return dataclasses.replace(self.motor, J=self.motor.J + shaft_inertia(self.vehicle))


SECTIONS = ('scenario', 'motor', 'parameter_change', 'load', 'vehicle', 'reference', 'faults',
            'controller', 'observers', 'ftc')


def parse(data, path: str = '<scenario>') -> Scenario:
    """Validate a scenario mapping. Raises ScenarioError('<file>: <key>: <reason>')."""
    from imftc_control.ftc import FTCParams
    from imftc_control.iolc import IOLCParams
    from imftc_ev.driver import ReferenceParams
    from imftc_ev.vehicle import VehicleParams
    from imftc_observers.ekf import EKFParams
    from imftc_observers.luenberger import LOParams
    from imftc_plant.faults import parse_dynamics_faults, parse_sensor_faults
    from imftc_plant.motor import MotorParams

    name = pathlib.Path(path).name
    try:
        if not isinstance(data, dict):
            raise ValueError(f'top level: expected a mapping of sections {SECTIONS}')
        for k in data:
            if k not in SECTIONS:
                raise ValueError(f'{k}: unknown section (allowed: {", ".join(SECTIONS)})')
        if 'scenario' not in data:
            raise ValueError('scenario: missing section (needs at least duration and Ts)')
        run = build(RunParams, data['scenario'], 'scenario')
        motor = build(MotorParams, data.get('motor'), 'motor')
        change = build(ParameterChange, data.get('parameter_change'), 'parameter_change')
        load = build(LoadParams, data.get('load'), 'load')
        vehicle = build(VehicleParams, data.get('vehicle'), 'vehicle')
        reference = build(ReferenceParams, data.get('reference'), 'reference')
        faults = data.get('faults') or {}
        if not isinstance(faults, dict):
            raise ValueError('faults: expected a mapping with keys sensor, dynamics')
        for k in faults:
            if k not in ('sensor', 'dynamics'):
                raise ValueError(f'faults.{k}: unknown key (allowed: sensor, dynamics)')
        sensor = parse_sensor_faults(faults.get('sensor') or [])
        dynamics = parse_dynamics_faults(faults.get('dynamics') or [])
        ctrl = data.get('controller') or {}
        if not isinstance(ctrl, dict):
            raise ValueError('controller: expected a mapping')
        for k in ctrl:
            if k not in ('mode', 'iolc', 'open_loop'):
                raise ValueError(f'controller.{k}: unknown key (allowed: mode, iolc, open_loop)')
        mode = ctrl.get('mode', 'iolc')
        if mode not in ('iolc', 'open_loop'):
            raise ValueError(f"controller.mode: expected 'iolc' or 'open_loop', got {mode!r}")
        iolc = build(IOLCParams, ctrl.get('iolc'), 'controller.iolc')
        open_loop = build(OpenLoopParams, ctrl.get('open_loop'), 'controller.open_loop')
        obs = data.get('observers') or {}
        if not isinstance(obs, dict):
            raise ValueError('observers: expected a mapping')
        for k in obs:
            if k not in ('lo', 'ekf'):
                raise ValueError(f'observers.{k}: unknown observer (allowed: lo, ekf)')
        lo = build(LOParams, obs.get('lo'), 'observers.lo')
        ekf = build(EKFParams, obs.get('ekf'), 'observers.ekf')
        ftc = build(FTCParams, data.get('ftc'), 'ftc')
    except ValueError as e:
        raise ScenarioError(f'{name}: {e}') from None
    return Scenario(path=str(path), run=run, motor=motor, parameter_change=change, load=load,
                    vehicle=vehicle, reference=reference, sensor_faults=sensor,
                    dynamics_faults=dynamics, controller_mode=mode, iolc=iolc,
                    open_loop=open_loop, lo=lo, ekf=ekf, ftc=ftc, raw=data)


def load(path) -> Scenario:
    """Read and validate a scenario file. Missing file / bad YAML -> ScenarioError (one line)."""
    import yaml
    p = pathlib.Path(path)
    if not p.is_file():
        raise ScenarioError(f'{path}: scenario file not found')
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ScenarioError(f'{p.name}: not valid YAML{where}: '
                            f'{getattr(e, "problem", e)}') from None
    return parse(data, str(p))
