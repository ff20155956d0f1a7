"""The one "finite number" check of every parameter validate() (pure stdlib; not in the paper).

Every parameter dataclass (motor, observers, controller, FTC, vehicle, driver, faults,
scenario) refuses a value that is not a real finite number with
``ValueError("<key>: must be a finite number[ <relation>], got <value>")``: a parameter file
with ``Rs: .nan``, ``Rs: true`` or ``Rs: "2"`` must stop the run with one line naming the key,
never reach the numerics (NaN propagates silently) nor raise a TypeError from inside a check
(``math.isfinite('2')``).
"""
from __future__ import annotations

import math
import numbers


def is_finite_number(v) -> bool:
    """A real, finite number: int, float or a numpy real scalar; not a bool (YAML ``true`` is
    no resistance), not a string, not NaN or +-inf."""
    return (isinstance(v, numbers.Real) and not isinstance(v, bool)
            and math.isfinite(v))


def finite_number(v, key: str, rel: str = '', ok=None, what: str = ''):
    """v itself if it is a finite number (is_finite_number) for which ``ok(v)`` holds;
    otherwise ValueError('<key>: <what>must be a finite number <rel>, got <v!r>').

    rel names the condition in the message ('> 0', '>= 0 (0: off)'), ok tests it; what
    qualifies the subject ('element 3 ')."""
    if not is_finite_number(v) or (ok is not None and not ok(v)):
        raise ValueError(f'{key}: {what}must be a finite number{" " + rel if rel else ""}, '
                         f'got {v!r}')
    return v


def positive(v) -> bool:
    return v > 0


def non_negative(v) -> bool:
    return v >= 0
