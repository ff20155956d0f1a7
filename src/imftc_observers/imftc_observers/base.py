"""The one observer interface (paper section 4) and the factory of the registered observers.

Every registered observer (the paper's two: adaptive Luenberger, eq. 31-34, :mod:`.luenberger`,
and extended Kalman filter, eq. 35-38, :mod:`.ekf`; the rotor-flux MRAS of Schauder 1992,
:mod:`.mras`, issue 11) estimates

    ``x_hat = [i_s_alpha, i_s_beta, phi_r_alpha, phi_r_beta, omega]``

(``omega`` MECHANICAL rad/s, as everywhere in the project) from the measured stator current and
the applied stator voltage, with the NOMINAL motor parameters (they do not know the plant's
Rs/Rr change of paper section 6). The rest of the code only uses this interface, so it never
needs to ask which observer it holds.

Timing contract of :meth:`Observer.step` (one call per control sample k, Ts apart):

* the posterior ``x_hat`` at t_{k-1} is propagated through the discretised model over
  [t_{k-1}, t_k] with the voltage ``u`` held (the voltage the inverter applied over that period)
  and the known current-dynamics disturbance ``d`` (A/s, the FTC's estimate of the eq. 1 fault
  f_s, so that the model matches the plant when the controller compensates f_s with eq. 43);
* ``i_pred`` is the a-priori current of that prediction, ``innovation = y_k - i_pred`` (the
  output error z_y of eq. 39/42 that the FTC residual is built on);
* the measurement ``y_k`` (already corrected by the caller for an estimated sensor fault)
  then corrects the prediction; ``x_hat`` becomes the posterior at t_k.

Discretisation (shared by both observers, not in the paper, which only writes the
continuous-time eq. 31 and the abstract map g of eq. 35): over one period the observer model is
LINEAR in z = (i_s, phi_r) because omega is held (the LO's omega_hat is a parameter of A; the
EKF's omega is a random-walk state, constant in the prediction). In complex notation
(i = i_s_alpha + j i_s_beta, phi = phi_r_alpha + j phi_r_beta, w_e = p*omega, paper eq. 2, 5):

    di/dt   = a1 i - a3 beta phi + g u + d,     beta = a5 + j w_e   (a2 = -a3 a5)
    dphi/dt = a4 i + beta phi

so z' = A z + b with a constant complex 2x2 matrix A and a constant input b = [g u + d, 0].
One period is advanced with the 4th-order Taylor polynomial of the exact solution,

    z_k = z_{k-1} + Ts (I + Ts A/2 + Ts^2 A^2/6 + Ts^3 A^3/24) (A z_{k-1} + b),

which for a linear system with held inputs is *identical* to one classical RK4 step; it is
evaluated in Horner form with Python complex scalars (4 products A*v, no allocation).
Why not forward Euler: the rotation term w_e*Ts is about 0.063 rad per step at 50 Hz and
Ts = 200 us, and Euler's amplitude growth per step for a rotation (~(w_e Ts)^2/2 = 2e-3) is
comparable to the rotor-flux decay Ts/Tr = 2.4e-3, so the open-loop flux model is biased by
about 12 % (measured); Heun/RK2 still gives 0.24 %, RK4 gives 5e-7 (tests/unit/test_observers.py
checks < 0.5 % over 0.2 s at 311 V / 50 Hz).
"""
from __future__ import annotations

import abc
import dataclasses
import math
from typing import Any, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from imftc_common.checks import finite_number, is_finite_number, non_negative, positive
from . import stage_kernel as _SK
from .registry import observer_type

ESTIMATE_NAMES = ('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega')
N_ESTIMATE = 5


class Observer(abc.ABC):
    """Common interface of the adaptive Luenberger observer and the EKF (paper section 4).

    Public attributes (read-only for callers; replaced, never mutated in place, every step, so a
    caller may keep a reference to the previous list/tuple):

    * ``name``: the registered name (imftc_observers.registry), e.g. ``'lo'``, ``'ekf'``.
    * ``x_hat``: posterior ``[i_s_alpha, i_s_beta, phi_r_alpha, phi_r_beta, omega]`` at t_k.
    * ``i_pred``: a-priori predicted stator current at t_k (from the posterior at t_{k-1}).
    * ``innovation``: ``y_k - i_pred`` (what the FTC residual, paper eq. 39, is built on).
    * ``Ts``: sample period (s); ``k``: number of ``step`` calls since construction/reset.
    """

    name: str = ''
    # True: the resistance-factor adaptation (gamma_r) holds its value. The observer stage
    # sets it once the FTC has detected a fault: from then on the measurement is corrected by
    # an estimate whose error would be read as a resistance change (measured, EKF-FTC on the
    # paper scenario: 12-20 s tracking RMSE 0.148 rad/s adapting, 0.090 held).
    hold_resistance: bool = False
    x_hat: List[float]
    i_pred: Tuple[float, float]
    innovation: Tuple[float, float]

    @abc.abstractmethod
    def step(self, y_alpha: float, y_beta: float, u_alpha: float, u_beta: float,
             d_alpha: float = 0.0, d_beta: float = 0.0) -> None:
        """Advance one sample: predict over [t_{k-1}, t_k] with u, d held, then correct with y_k.

        y: measured stator current at t_k (A), already corrected for an estimated sensor fault.
        u: stator voltage applied (held) over [t_{k-1}, t_k] (V).
        d: known additive disturbance of di_s/dt over [t_{k-1}, t_k] (A/s), the FTC's
           estimate of the eq. 1 fault f_s.
        """

    @abc.abstractmethod
    def reset(self, x_hat: Sequence[float]) -> None:
        """Restart from the given estimate (bumpless observer swap); see the subclasses."""

    # -- conveniences shared by both observers (not part of the paper) -------------------
    def _setup(self, motor, Ts: float, params, default_params):
        """Validated construction shared by both observers; returns the NOMINAL eq. 5
        coefficients (the observers never see the plant's Rs/Rr change)."""
        motor.validate()
        self.params = default_params() if params is None else params
        self.params.validate()
        self.motor = motor
        self.Ts = check_Ts(Ts)
        self.coeffs = motor.coefficients()
        return self.coeffs

    @property
    def omega_hat(self) -> float:
        """Estimated mechanical speed (rad/s)."""
        return self.x_hat[4]

    @property
    def flux_hat(self) -> float:
        """Estimated rotor-flux magnitude |phi_r| (Wb)."""
        return math.hypot(self.x_hat[2], self.x_hat[3])


P_REGEN = _SK.P_REGEN   # W: estimated mechanical power below -P_REGEN counts as regenerating


def resistance_step(kappa: float, e: complex, i_pred: complex, phi_pred: complex,
                    omega: float, c, rate: float, lo: float, hi: float) -> float:
    """One step of the resistance-factor adaptation (not in the paper; Kubota, Matsuse &
    Nakano, IEEE TIA 29(2) 1993, stator-resistance adaptation of the adaptive flux observer).

    The plant's Rs and Rr are taken as kappa x nominal (both windings heat together; the issue's
    mismatch cases scale them together). Every coefficient of eq. 5 that holds a resistance is
    proportional to it: a1, a2, a4, a5 = kappa x nominal. The gradient of the current equation
    (eq. 2 rows 1-2) with respect to kappa is g = a1 i + a2 phi (A/s per unit), so the current
    error e = y - i_pred grows along +g when the true kappa is larger; the normalised gradient
    law ``kappa += rate Re(conj(e) g) / (|g|^2 + G0^2)`` (rate = gamma_r |a1| Ts, G0 = 10 A/s
    for standstill without current) drives it to the plant's. At steady state g reduces to
    -(Rs i_d + (Rs + Rr Lm^2/Lr^2) i_q)/(sigma Ls) in the flux frame: Kubota's e . i_hat law
    plus the rotor part, which is what makes the flux estimate right through zero speed, where
    Rs i is the whole stator voltage. kappa is clamped to [lo, hi].

    Frozen while regenerating (omega x torque < -P_REGEN = -1 W, from the estimates; the
    margin keeps it adapting at standstill, where the estimated power is noise): there the
    speed-adaptive observer with Rs adaptation has an unstable region at low speed (Kubota,
    Sato, Tamura, Matsuse, IEEE TIA 38(4) 2002; Hinkkanen & Luomi, IEEE TIE 51(6) 2004), where a
    resistance error and a speed error give nearly the same current error. Measured here (LO,
    Rs = Rr x 2, decelerating 50 -> -50 rad/s with the vehicle): adapting through the braking
    phase swung the true flux to 0.83-1.34 x its reference (rate 15 1/s); frozen, it stays
    within a few per cent. Resistance is thermal (minutes): holding it through a braking
    transient loses nothing.

    Compiled: :func:`.stage_kernel.resistance_step` (the observers' kernels call it).
    """
    return _SK.resistance_step(kappa, e.real, e.imag, i_pred.real, i_pred.imag, phi_pred.real,
                               phi_pred.imag, omega, c.a1, c.a2, c.k_T, rate, lo, hi)


def check_resistance_params(p, prefix: str) -> None:
    """gamma_r >= 0 (0: off) and 0 < r_factor_min <= 1 <= r_factor_max (observer params)."""
    finite_number(p.gamma_r, f'{prefix}.gamma_r', '>= 0 (0: off)', non_negative)
    lo, hi = p.r_factor_min, p.r_factor_max
    if not (is_finite_number(lo) and 0 < lo <= 1):
        raise ValueError(f'{prefix}.r_factor_min: must be in (0, 1], got {lo!r}')
    finite_number(hi, f'{prefix}.r_factor_max', '>= 1', lambda v: v >= 1)


def resistance_vector(p, c, Ts: float, nominal) -> np.ndarray:
    """The observers' auxiliary kernel array (stage_kernel R_* layout): kappa = 1, not held,
    step 0, the adaptation of params ``p`` (gamma_r, clamp) on the NOMINAL coefficients ``c``
    and the ``nominal`` values of the constants that scale with kappa. Not in the paper."""
    r = np.zeros(_SK.R_LEN)
    r[_SK.R_KAPPA] = 1.0
    r[_SK.R_ADAPT] = 1.0 if p.gamma_r > 0 else 0.0
    r[_SK.R_RATE] = p.gamma_r * abs(c.a1) * Ts
    r[_SK.R_LO], r[_SK.R_HI] = p.r_factor_min, p.r_factor_max
    r[_SK.R_A1], r[_SK.R_A2], r[_SK.R_KT] = c.a1, c.a2, c.k_T
    r[_SK.R_N0:_SK.R_N0 + len(nominal)] = nominal
    return r


class KernelObserver(Observer):
    """An observer whose step is a compiled kernel (stage_kernel): its counters and its
    resistance factor live in the kernel's auxiliary array ``_r`` (resistance_vector), so the
    observer stage's kernel and this object see one state. Not in the paper."""

    _r: np.ndarray
    _x: np.ndarray                  # the posterior estimate (view of the kernel state)
    _out: np.ndarray                # the kernel's per-step outputs
    _O_IPRED: Tuple[int, int]       # positions in _out of i_pred, innovation
    _O_INNOV: Tuple[int, int]

    @property
    def x_hat(self) -> List[float]:
        """Posterior [i_s_alpha, i_s_beta, phi_r_alpha, phi_r_beta, omega] (a new list; the
        first five states, whatever else the kernel's state holds)."""
        return self._x[:5].tolist()

    @property
    def i_pred(self) -> Tuple[float, float]:
        """A-priori stator current at t_k."""
        a, b = self._O_IPRED
        return float(self._out[a]), float(self._out[b])

    @property
    def innovation(self) -> Tuple[float, float]:
        """y_k - i_pred."""
        a, b = self._O_INNOV
        return float(self._out[a]), float(self._out[b])

    @property
    def hold_resistance(self) -> bool:
        """True: the resistance factor holds its value (Observer.hold_resistance)."""
        return bool(self._r[_SK.R_HOLD] != 0.0)

    @hold_resistance.setter
    def hold_resistance(self, v: bool) -> None:
        self._r[_SK.R_HOLD] = 1.0 if v else 0.0

    @property
    def k(self) -> int:
        """Number of step calls since construction/reset."""
        return int(self._r[_SK.R_K])

    @property
    def r_factor(self) -> float:
        """Resistance factor kappa (plant Rs, Rr taken as kappa x nominal)."""
        return float(self._r[_SK.R_KAPPA])


def check_state(x_hat: Sequence[float], who: str) -> List[float]:
    """Validate a 5-element estimate; return it as a list of floats (ValueError otherwise)."""
    try:
        vals = [float(v) for v in x_hat]
    except (TypeError, ValueError):
        raise ValueError(f'{who}.x_hat: must be a sequence of 5 numbers, got {x_hat!r}') from None
    if len(vals) != N_ESTIMATE:
        raise ValueError(f'{who}.x_hat: must have 5 elements {ESTIMATE_NAMES}, got {len(vals)}')
    for name, v in zip(ESTIMATE_NAMES, vals):
        if not math.isfinite(v):
            raise ValueError(f'{who}.x_hat: {name} must be finite, got {v!r}')
    return vals


def check_Ts(Ts: float) -> float:
    """Validate the sample period."""
    return float(finite_number(Ts, 'observer.Ts', '> 0', positive))


def params_from_mapping(cls, cfg: Mapping[str, Any], prefix: str):
    """Build the frozen params dataclass ``cls`` from a mapping; unknown keys are rejected."""
    names = {f.name for f in dataclasses.fields(cls)}
    for key in cfg:
        if key not in names:
            raise ValueError(f'{prefix}.{key}: unknown key (expected one of {sorted(names)})')
    kwargs = {}
    for key, val in cfg.items():
        if isinstance(val, list):
            val = tuple(val)
        kwargs[key] = val
    p = cls(**kwargs)
    p.validate()
    return p


def _params(name: str, config: Any, params_cls):
    """The observer's own parameters: ``None`` (defaults), an instance of its params dataclass,
    or a flat mapping of its keys."""
    prefix = f'observer.{name}'
    if config is None:
        p = params_cls()
        p.validate()
        return p
    if isinstance(config, params_cls):
        config.validate()
        return config
    if isinstance(config, Mapping):
        return params_from_mapping(params_cls, config, prefix)
    raise ValueError(f'{prefix}: config must be None, a mapping or {params_cls.__name__}, '
                     f'got {type(config).__name__}')


def make_observer(name: str, motor, Ts: float, config: Any = None,
                  x0: Optional[Sequence[float]] = None) -> Observer:
    """Build the registered observer ``name`` (imftc_observers.registry) on the NOMINAL
    ``motor`` parameters.

    ``config``: see :func:`_params`. ``x0``: optional initial estimate (default zeros).
    Raises ``ValueError("observer: unknown observer 'xyz' (expected 'lo', 'ekf' or ...)")``.
    Not in the paper (software structure).
    """
    t = observer_type(name)
    return t.cls(motor, Ts, _params(name, config, t.params), x0=x0)
