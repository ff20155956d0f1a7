"""The observer registry: name -> params class + implementation, registered once.

An observer module defines ``OBSERVER = ObserverType(name, ParamsClass, ObserverClass)`` and
declares it as an entry point of group ``imftc.observers`` in this package's setup.py, e.g.
``'mras = imftc_observers.mras:OBSERVER'``. Everything else takes the names and the types from
here (the scenario's ``observers`` section, ``make_observer``, the observer node) or, in the
bottom layer, from the same entry points' names (``imftc_common.extensions``: the contract's
frame_ids and the topology's observer nodes). Not in the paper (software structure).
"""
from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass

from imftc_common.extensions import OBSERVERS, observer_names


@dataclass(frozen=True)
class ObserverType:
    """A registered observer: its name (the estimate's frame_id), its frozen params dataclass
    (scenario section ``observers.<name>``, with ``validate(prefix)``) and its class, built as
    ``cls(motor, Ts, params, x0=...)`` (an ``imftc_observers.base.Observer``)."""

    name: str
    params: type
    cls: type


@functools.lru_cache(maxsize=None)
def observer_types() -> dict:
    """name -> ObserverType of every registered observer, in the names' order (sorted:
    imftc_common.extensions.registered_names)."""
    eps = {ep.name: ep for ep in importlib.metadata.entry_points(group=OBSERVERS)}
    out = {}
    for name in observer_names():
        t = eps[name].load()
        if not isinstance(t, ObserverType) or t.name != name or t.cls.name != name:
            raise RuntimeError(f'entry point {OBSERVERS}:{name} = {eps[name].value} is not the '
                               f"ObserverType of an observer named '{name}'")
        out[name] = t
    return out


def name_error(name: str):
    """None if ``name`` is a registered observer, else the one-line reason "unknown observer
    'x' (expected ...)" that every tool prefixes with its own name."""
    if name in observer_types():
        return None
    return f"unknown observer '{name}' (expected {expected()})"


def observer_type(name: str) -> ObserverType:
    """The registered observer ``name``; ValueError naming the registered ones otherwise."""
    err = name_error(name)
    if err:
        raise ValueError(f'observer: {err}')
    return observer_types()[name]


def expected() -> str:
    """"'lo', 'ekf' or 'mras'": the registered names, for error messages."""
    names = [repr(n) for n in observer_types()]
    return names[0] if len(names) == 1 else ', '.join(names[:-1]) + ' or ' + names[-1]
