"""Names that middle packages register for the bottom layer to use, without an upward import.

The contract (the estimate's frame_ids) and the topology (one observer node per observer) need
the NAMES of the registered observers. They cannot import imftc_observers (it sits above them),
and a standalone node executable of a middle package (``controller_node``, ``fault_injector_node``
started alone by a test) has no top layer above it to pass them in. So the names are injected by
the installed packages' metadata: imftc_observers declares each observer as an entry point of
group ``imftc.observers`` in its setup.py (the observer registry, ``imftc_observers.registry``,
loads the same entry points). Reading the names loads no module. Not in the paper.
"""
from __future__ import annotations

import importlib.metadata

OBSERVERS = 'imftc.observers'


def registered_names(group: str) -> tuple:
    """The entry-point names of ``group``, each once, SORTED: the installed metadata does not
    keep setup.py's declaration order (setuptools writes entry_points.txt sorted), so the order
    is defined here rather than left to the installer; node lists, messages, reports and the
    standby choice of run_graph follow it."""
    return tuple(sorted({ep.name for ep in importlib.metadata.entry_points(group=group)}))


def observer_names() -> tuple:
    """The registered observers' names (frame_ids of /observer/estimate, node instances)."""
    names = registered_names(OBSERVERS)
    if not names:
        raise RuntimeError(f'no observer registered (entry points {OBSERVERS!r}): is '
                           f'imftc_observers installed (scripts/setup.sh)?')
    return names
