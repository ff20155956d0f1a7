"""Speed and flux observers behind one interface (LO, EKF, MRAS), their registry, the node."""

from .base import ESTIMATE_NAMES, Observer, make_observer  # noqa: F401  (pure stdlib)
