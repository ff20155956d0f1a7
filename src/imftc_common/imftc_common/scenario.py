"""Scenario files (ros_ws/scenarios/*.yaml): the generic schema builder and the shared sections.

A scenario is the single source of truth of a run: the monolithic simulator and every graph node
load the same file and build their core objects from it, so they cannot disagree. Unknown keys,
wrong types and impossible values raise ``ScenarioError`` with a one-line message that names the
offending key, e.g. ``paper.yaml: motor.Lm: Lm^2 must be < Ls*Lr ...``.

This module is the bottom layer's part (docs/architecture.md, layers):

* ``build`` / ``_coerce``: a frozen params dataclass from a YAML mapping, naming bad keys;
* ``Section``: one top-level section of the file and the fields it gives the scenario object;
* the sections every package shares (``COMMON_SECTIONS``), whose types live in imftc_common:
    scenario:  RunParams (name, duration [s], Ts [s], n_sub, seed)
    motor:     imftc_common.motor_params.MotorParams (the TRUE plant; paper Table 2)
    load:      LoadParams (model: vehicle | constant; torque [N.m])
    vehicle:   imftc_common.vehicle_params.VehicleParams
  and ``BaseScenario``, the typed object they fill (with the drive-train model);
* ``parse`` / ``load``: validate a mapping / a file against a list of sections.

Each middle package declares its own sections and a ``BaseScenario`` subclass typed with their
fields in its ``schema`` module; the full assembly (every section, the typed ``Scenario``) is
the top's, ``imftc_bringup.scenario``. A node loads the file with the sections of its package
(``strict=False``: the sections of other packages are left to the launcher, which validated the
whole file before starting any node).
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence, Type, TypeVar

from imftc_common.motor_params import MotorParams
from imftc_common.vehicle_params import VehicleParams, shaft_inertia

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


@dataclass(frozen=True, kw_only=True)
class BaseScenario:
    """The sections every package uses; packages extend it with their own (``schema`` modules)."""

    path: str
    run: RunParams
    motor: MotorParams
    load: LoadParams
    vehicle: VehicleParams
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def drive_model(self) -> MotorParams:
        """Motor parameters of the whole drive train: the wheel inertia referred to the shaft
        (J_w/G^2) is added to the motor's J when the vehicle is the load. The plant, the
        observers and the controller all use this J; only Rs/Rr change without them knowing."""
        if self.load.model != 'vehicle':
            return self.motor
        return dataclasses.replace(self.motor, J=self.motor.J + shaft_inertia(self.vehicle))


@dataclass(frozen=True)
class Section:
    """A top-level section of a scenario file.

    ``parse(value)`` gets the section's YAML value (None when absent), raises
    ``ValueError('<key>: <reason>')`` for a bad one and returns the scenario fields it gives,
    e.g. ``{'sensor_faults': (...), 'dynamics_faults': (...)}`` for ``faults``.
    """

    key: str
    parse: Callable[[Any], Mapping[str, Any]]


def params_section(key: str, cls, attr: str = '') -> Section:
    """The section ``key`` holding one params dataclass ``cls`` (scenario field ``attr``)."""
    return Section(key, lambda v: {attr or key: build(cls, v, key)})


COMMON_SECTIONS = (params_section('scenario', RunParams, 'run'),
                   params_section('motor', MotorParams),
                   params_section('load', LoadParams),
                   params_section('vehicle', VehicleParams))

S = TypeVar('S', bound=BaseScenario)


def parse(data, path: str, sections: Sequence[Section], cls: Type[S], strict: bool = True) -> S:
    """Validate a scenario mapping against ``sections``; build ``cls`` from their fields.

    strict: a top-level key that is not one of the sections is an error (the full assembly);
    otherwise it is skipped (a node's own sections). Raises ScenarioError('<file>: <key>: ...').
    """
    name = pathlib.Path(path).name
    keys = tuple(s.key for s in sections)
    fields_ = {}
    try:
        if not isinstance(data, dict):
            raise ValueError(f'top level: expected a mapping of sections {keys}')
        if strict:
            for k in data:
                if k not in keys:
                    raise ValueError(f'{k}: unknown section (allowed: {", ".join(keys)})')
        if 'scenario' not in data:
            raise ValueError('scenario: missing section (needs at least duration and Ts)')
        for s in sections:
            fields_.update(s.parse(data.get(s.key)))
    except ValueError as e:
        raise ScenarioError(f'{name}: {e}') from None
    return cls(path=str(path), raw=data, **fields_)


def read(path) -> dict:
    """The YAML mapping of a scenario file. Missing file / bad YAML -> ScenarioError (one line)."""
    import yaml
    p = pathlib.Path(path)
    if not p.is_file():
        raise ScenarioError(f'{path}: scenario file not found')
    try:
        return yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ScenarioError(f'{p.name}: not valid YAML{where}: '
                            f'{getattr(e, "problem", e)}') from None


def load(path, sections: Sequence[Section], cls: Type[S], strict: bool = True) -> S:
    """Read and validate a scenario file against ``sections`` (see ``parse``)."""
    return parse(read(path), str(path), sections, cls, strict)


def node_loader(sections: Sequence[Section], cls: Type[S]) -> Callable[[Any], S]:
    """``load_scenario(path)`` of a package's nodes: the shared sections and the package's own,
    the others skipped (strict=False: the launcher validated the whole file)."""
    def load_scenario(path) -> S:
        return load(path, sections, cls, strict=False)
    return load_scenario
