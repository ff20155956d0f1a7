"""Fault models: current-sensor faults and the eq. 1 "actuator" fault f_s (paper section 2.1).

Two distinct fault paths, kept apart on purpose:

1. **Current-sensor faults** (:class:`SensorFault`, :class:`SensorFaultInjector`). They corrupt
   only the *measured* stator current that the observers/controller see; the plant state is
   untouched. The paper's harmonic fault (eq. 6-7),

   ``i_s_alpha -> i_s_alpha + F_hs1``, ``F_hs1 = sum_i A_i sin(omega_i t + phi_i)``,
   ``i_s_beta  -> i_s_beta  + F_hs2``, ``F_hs2 = sum_i A_i cos(omega_i t + phi_i)``,

   is the ``harmonic`` fault on channel ``'alpha_beta'``. Equivalently (eq. 8-11, exosystem
   view) the harmonic is the output ``Theta_1 psi_f``/``Theta_2 psi_f`` of the linear
   oscillator ``psi_f' = lambda_f psi_f`` with 2x2 blocks ``[[0, w_i], [-w_i, 0]]``; see
   :func:`harmonic_exosystem` / :func:`exosystem_state`. The other sensor faults (offset, gain,
   stuck, dropout, noise, single-phase harmonic) are not in the paper; they are the standard
   current-sensor fault classes and act on the individual phase sensors a, b, c.

2. **Dynamics ("actuator") fault** f_s (eq. 1, ``x' = F + G u + gamma f_s``, gamma = [I2; 0]):
   :class:`DynamicsFault` / :class:`DynamicsFaultSource` / :func:`dynamics_fault` give
   ``(f_s1, f_s2)`` in A/s, which the plant adds to ``di_s_alpha/dt``, ``di_s_beta/dt``
   (``motor.derivatives(..., f_s1, f_s2)``). It uses the eq. 7 waveform with A_i in A/s.

Sensor measurement chain (deterministic, documented order), for every control sample t:

* true phase currents ``x_a, x_b, x_c = inverse_clarke(i_alpha, i_beta)`` (zero-sequence free);
* per phase, in this order:

  1. ``gain``:    ``m = (1 + gain_error) * x`` (several active gain faults on one phase multiply);
  2. ``offset``:  ``m += bias`` (summed; the offset is *not* scaled by the gain);
  3. ``harmonic``: ``m += sum A sin(w t + phi)`` for a phase-channel harmonic, and
     ``m += inverse_clarke(F_hs1, F_hs2)[phase]`` for an ``'alpha_beta'`` harmonic (so that,
     by linearity, Clarke of the result adds exactly eq. 7 to alpha/beta);
  4. ``noise``:   ``m += std * N(0, 1)`` (one draw per active noise fault, in list order, from the
     injector's ``numpy.random.default_rng(seed)``);
  5. override ``stuck`` / ``dropout``: the phase output is replaced by the value frozen at the
     fault's first active sample (the output of steps 1-4 at that sample, or ``value`` if
     given), or by 0. If several overrides are active on one phase, the *last one in the fault
     list* wins.

* measured ``(i_alpha, i_beta) = clarke(m_a, m_b, m_c)``.

Fast paths: with no active fault the inputs are returned unchanged (bitwise); with only
``'alpha_beta'`` harmonics active the result is ``(i_alpha + F_hs1, i_beta + F_hs2)`` computed
directly (identical to the general chain up to ~1 ulp rounding of the Clarke round trip).

The chain runs compiled (:mod:`.motor_kernel`, numba): what the faults active on an interval
between fault boundaries do is compiled once into a plan (``_Plan``), where gains and offsets
are the per-phase coefficients of steps 1-2 and every other fault type adds operations, one
kernel branch per operation code (``motor_kernel.OP_*``), run in chain order.

A fault is active for ``start <= t < end`` (``end`` may be ``math.inf``). Frequencies are the
total pulsation frequency in Hz (the paper's ``omega_i = 2 pi (f_i + f_a)``, eq. 9, i.e. the
caller folds ``f_a`` into ``frequency_hz``); a negative frequency is allowed (it reverses the
rotation sense of the (sin, cos) pair).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, Optional, Sequence, Tuple

import numpy as np

from imftc_common.checks import finite_number
from . import motor_kernel as K

TWO_PI = 2.0 * math.pi

PHASE_CHANNELS = ('a', 'b', 'c')
HARMONIC_CHANNELS = ('alpha_beta',) + PHASE_CHANNELS
DYNAMICS_FAULT_TYPE = 'dynamics_harmonic'
_DYNAMICS_KEYS = frozenset(('type', 'components', 'start', 'end'))
_COMPONENT_KEYS = frozenset(('frequency_hz', 'amplitude', 'phase'))


def _is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


_check_finite = finite_number      # (v, key): the one finite-number check (imftc_common.checks)


def _check_window(start, end, prefix: str) -> None:
    _check_finite(start, f'{prefix}.start')
    if not _is_real(end) or math.isnan(end):
        raise ValueError(f'{prefix}.end: must be a number or inf, got {end!r}')
    if not end > start:
        raise ValueError(f'{prefix}.end: must be > start ({start!r}), got {end!r}')


# --------------------------------------------------------------------------------------------
# Data classes
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HarmonicComponent:
    """One harmonic of paper eq. 7: ``A sin(omega t + phi)`` / ``A cos(omega t + phi)``.

    ``omega = 2 pi frequency_hz`` (eq. 9's ``omega_i = 2 pi (f_i + f_a)`` with ``f_a`` folded
    in). ``amplitude`` is in A for a sensor fault (eq. 6-7) and in A/s for the dynamics fault
    f_s (eq. 1). ``phase`` in rad.
    """

    frequency_hz: float
    amplitude: float
    phase: float = 0.0

    def validate(self, prefix: str = 'component') -> None:
        """Raise ValueError('<prefix>.<key>: reason') for non-finite numbers."""
        for key in ('frequency_hz', 'amplitude', 'phase'):
            _check_finite(getattr(self, key), f'{prefix}.{key}')

    @property
    def omega(self) -> float:
        """Pulsation omega_i = 2 pi f (rad/s), paper eq. 7/9."""
        return TWO_PI * self.frequency_hz


def _validate_components(components, prefix: str) -> None:
    if not isinstance(components, tuple) or len(components) == 0:
        raise ValueError(f'{prefix}.components: must be a non-empty tuple of '
                         f'HarmonicComponent, got {components!r}')
    for k, c in enumerate(components):
        if not isinstance(c, HarmonicComponent):
            raise ValueError(f'{prefix}.components[{k}]: must be a HarmonicComponent, '
                             f'got {c!r}')
        c.validate(f'{prefix}.components[{k}]')


class _PlanBuilder:
    """What the active faults of one interval add up to (filled by each fault's ``add_to``)."""

    def __init__(self):
        self.ab = []                       # (omega, A, phi) of the alpha-beta harmonics
        self.phase = False                 # a per-phase fault is active
        self.gain = [1.0, 1.0, 1.0]
        self.offset = [0.0, 0.0, 0.0]
        self.ops = []                      # (code, phase, fault index, p0, p1, p2), list order
        self.stuck_ids = set()             # stuck faults frozen at their first active output

    def op(self, code: int, j: int, i: int, *params: float) -> None:
        """A chain operation (motor_kernel.OP_*) of fault i on phase j."""
        self.phase = True
        self.ops.append((code, j, i) + params + (0.0,) * (3 - len(params)))


@dataclass(frozen=True)
class SensorFault:
    """One current-sensor fault on ``channel``, active for ``start <= t < end`` (seconds).

    The base of the sensor fault types; each type is one small subclass below, registered in
    ``SENSOR_FAULTS`` (type name -> class), which the YAML parser takes the types, their keys
    and their required keys from. A type says what it does to the measurement in ``add_to``
    (the injector's per-interval plan; the order of the chain is the module docstring's).
    Offset/gain/stuck/dropout/noise are not in the paper (classical current-sensor faults).
    """

    channel: str
    start: float
    end: float = math.inf

    type: ClassVar[str] = ''
    CHANNELS: ClassVar[tuple] = PHASE_CHANNELS
    REQUIRED: ClassVar[tuple] = ()         # type keys a YAML entry must give

    def validate(self, prefix: str = 'fault') -> None:
        """Raise ValueError('<prefix>.<key>: reason') (e.g. 'faults[2].std: ...')."""
        if self.channel not in self.CHANNELS:
            raise ValueError(f'{prefix}.channel: {self.channel!r} is not valid for type '
                             f'{self.type!r}; expected one of {self.CHANNELS}')
        _check_window(self.start, self.end, prefix)

    def active(self, t: float) -> bool:
        """True for start <= t < end."""
        return self.start <= t < self.end

    def add_to(self, plan: _PlanBuilder, i: int) -> None:
        """Add this fault (index i of the injector's list) to an interval's plan."""
        raise NotImplementedError

    @property
    def _j(self) -> int:
        return PHASE_CHANNELS.index(self.channel)


@dataclass(frozen=True, kw_only=True)
class HarmonicFault(SensorFault):
    """``components`` (tuple of :class:`HarmonicComponent`, amplitudes in A).
    ``channel='alpha_beta'``: paper eq. 6-7, ``i_alpha += sum A sin(w t + phi)``,
    ``i_beta += sum A cos(w t + phi)``. ``channel`` in a/b/c: ``i_x += sum A sin(w t + phi)``
    (not in the paper)."""

    components: Tuple[HarmonicComponent, ...]
    type: ClassVar[str] = 'harmonic'
    CHANNELS: ClassVar[tuple] = HARMONIC_CHANNELS
    REQUIRED: ClassVar[tuple] = ('components',)

    def validate(self, prefix: str = 'fault') -> None:
        super().validate(prefix)
        _validate_components(self.components, prefix)

    def add_to(self, plan, i):
        terms = [(c.omega, c.amplitude, c.phase) for c in self.components]
        if self.channel == 'alpha_beta':
            plan.ab.extend(terms)
        else:
            for term in terms:
                plan.op(K.OP_HARMONIC, self._j, i, *term)


@dataclass(frozen=True, kw_only=True)
class OffsetFault(SensorFault):
    """``bias`` (A): ``i_x += bias``."""

    bias: float
    type: ClassVar[str] = 'offset'
    REQUIRED: ClassVar[tuple] = ('bias',)

    def validate(self, prefix: str = 'fault') -> None:
        super().validate(prefix)
        _check_finite(self.bias, f'{prefix}.bias')

    def add_to(self, plan, i):
        plan.phase = True
        plan.offset[self._j] += self.bias


@dataclass(frozen=True, kw_only=True)
class GainFault(SensorFault):
    """``gain_error`` (-): ``i_x = (1 + gain_error) i_x``."""

    gain_error: float
    type: ClassVar[str] = 'gain'
    REQUIRED: ClassVar[tuple] = ('gain_error',)

    def validate(self, prefix: str = 'fault') -> None:
        super().validate(prefix)
        _check_finite(self.gain_error, f'{prefix}.gain_error')

    def add_to(self, plan, i):
        plan.phase = True
        plan.gain[self._j] *= 1.0 + self.gain_error


@dataclass(frozen=True, kw_only=True)
class StuckFault(SensorFault):
    """``value`` (A) or None: output frozen at ``value``, or at the sensor's output at the
    first active sample when None."""

    value: Optional[float] = None
    type: ClassVar[str] = 'stuck'

    def validate(self, prefix: str = 'fault') -> None:
        super().validate(prefix)
        if self.value is not None:
            _check_finite(self.value, f'{prefix}.value')

    def add_to(self, plan, i):
        if self.value is None:
            plan.op(K.OP_HOLD, self._j, i)
            plan.stuck_ids.add(i)
        else:
            plan.op(K.OP_SET, self._j, i, self.value)


@dataclass(frozen=True, kw_only=True)
class DropoutFault(SensorFault):
    """Output 0."""

    type: ClassVar[str] = 'dropout'

    def add_to(self, plan, i):
        plan.op(K.OP_SET, self._j, i, 0.0)


@dataclass(frozen=True, kw_only=True)
class NoiseFault(SensorFault):
    """``std`` (A): additive zero-mean Gaussian noise."""

    std: float
    type: ClassVar[str] = 'noise'
    REQUIRED: ClassVar[tuple] = ('std',)

    def validate(self, prefix: str = 'fault') -> None:
        super().validate(prefix)
        _check_finite(self.std, f'{prefix}.std')
        if self.std < 0:
            raise ValueError(f'{prefix}.std: must be >= 0, got {self.std!r}')

    def add_to(self, plan, i):
        plan.op(K.OP_NOISE, self._j, i, self.std)


# The sensor fault types, registered once (type name -> class): the YAML parser, the scenario
# schema and the docs take them from here.
SENSOR_FAULTS = {c.type: c for c in (HarmonicFault, OffsetFault, GainFault, StuckFault,
                                     DropoutFault, NoiseFault)}


@dataclass(frozen=True)
class DynamicsFault:
    """Paper eq. 1 actuator fault ``gamma f_s`` with the eq. 7 waveform, A_i in A/s.

    ``f_s1 = sum A_i sin(omega_i t + phi_i)``, ``f_s2 = sum A_i cos(omega_i t + phi_i)`` for
    ``start <= t < end``, else 0. gamma = [I2; 0] (eq. 4): f_s adds to di_s_alpha/dt and
    di_s_beta/dt only.
    """

    components: Tuple[HarmonicComponent, ...]
    start: float
    end: float = math.inf

    type = DYNAMICS_FAULT_TYPE  # class attribute (not a field): the only dynamics fault type

    def validate(self, prefix: str = 'fault') -> None:
        """Raise ValueError('<prefix>.<key>: reason')."""
        _check_window(self.start, self.end, prefix)
        _validate_components(self.components, prefix)

    def active(self, t: float) -> bool:
        """True for start <= t < end."""
        return self.start <= t < self.end

    def value(self, t: float) -> Tuple[float, float]:
        """(f_s1, f_s2) in A/s at time t (paper eq. 1 with eq. 7 waveform)."""
        if not (self.start <= t < self.end):
            return 0.0, 0.0
        f1 = f2 = 0.0
        for c in self.components:
            arg = TWO_PI * c.frequency_hz * t + c.phase
            f1 += c.amplitude * math.sin(arg)
            f2 += c.amplitude * math.cos(arg)
        return f1, f2


# --------------------------------------------------------------------------------------------
# Exosystem view (paper eq. 8-11)
# --------------------------------------------------------------------------------------------
def harmonic_exosystem(components: Sequence[HarmonicComponent]):
    """Paper eq. 8-11 for a list of n harmonics: returns (lambda_f, Theta_1, Theta_2).

    ``lambda_f`` (2n x 2n) = diag([[0, w_i], [-w_i, 0]]) (eq. 9); ``Theta_1 = [1 0 1 0 ...]``,
    ``Theta_2 = [0 1 0 1 ...]`` (eq. 11). With ``psi_f = exosystem_state(components, t)``,
    ``psi_f' = lambda_f psi_f`` and ``Theta_1 psi_f = F_hs1``, ``Theta_2 psi_f = F_hs2``
    (eq. 10 == eq. 6-7). The paper's 4 n_f + 2 states are the special case of its particular
    rotor/stator frequency list; here n is simply len(components).
    """
    n = len(components)
    lam = np.zeros((2 * n, 2 * n))
    theta1 = np.zeros(2 * n)
    theta2 = np.zeros(2 * n)
    for k, c in enumerate(components):
        w = c.omega
        lam[2 * k, 2 * k + 1] = w
        lam[2 * k + 1, 2 * k] = -w
        theta1[2 * k] = 1.0
        theta2[2 * k + 1] = 1.0
    return lam, theta1, theta2


def exosystem_state(components: Sequence[HarmonicComponent], t: float) -> np.ndarray:
    """psi_f(t) of paper eq. 8: [A_1 sin(w_1 t + phi_1), A_1 cos(w_1 t + phi_1), ...]."""
    psi = np.empty(2 * len(components))
    for k, c in enumerate(components):
        arg = c.omega * t + c.phase
        psi[2 * k] = c.amplitude * math.sin(arg)
        psi[2 * k + 1] = c.amplitude * math.cos(arg)
    return psi


# --------------------------------------------------------------------------------------------
# Sensor fault injector
# --------------------------------------------------------------------------------------------
# The noise comes in blocks of standard normals drawn from the injector's generator. A
# Generator's stream does not depend on how it is cut into calls (standard_normal(n) gives the
# n values of n scalar draws: ziggurat on 64-bit words, nothing carried between calls;
# tests/unit/test_plant_kernels.py), so the block size changes no value, only how often the
# kernel returns to Python for a refill (EV_NOISE): paper.yaml's 3 noisy phases draw 300,003
# values, 5 refills of 65,536 (293 of 1,024).
_NOISE_BLOCK = 1 << 16
_ZERO_ERR = (0.0, 0.0, 0.0, 0.0, 0.0)


class _Plan:
    """Pre-digested set of faults active on one interval between fault boundaries."""

    __slots__ = ('n_active', 'ab', 'phase', 'gain', 'offset', 'ops', 'stuck_ids')

    def __init__(self, faults, active_ids):
        p = _PlanBuilder()
        for i in active_ids:
            faults[i].add_to(p, i)
        self.n_active = len(active_ids)
        self.ab = tuple(p.ab)
        self.phase = p.phase
        self.gain = tuple(p.gain)
        self.offset = tuple(p.offset)
        # steps 3-5 of the chain in order, fault-list order within a step (a stable sort)
        self.ops = tuple(sorted(p.ops, key=lambda op: K.CHAIN_STEP[op[0]]))
        self.stuck_ids = frozenset(p.stuck_ids)


class SensorFaultInjector:
    """Corrupts the measured stator current (paper eq. 6-7 plus per-phase sensor faults).

    ``measure(t, i_alpha, i_beta)`` runs the chain of the module docstring, compiled
    (:func:`.motor_kernel.sensor_measure`; ``jit_args`` are its arrays, also the injector
    stage's). Deterministic: the noise comes from ``numpy.random.default_rng(seed)`` owned
    here, one value per active noise fault per call (list order), drawn in blocks
    (``event``); the same sequence of calls gives bitwise-identical outputs. ``reset()``
    restores the initial state (RNG and stuck memory).
    """

    def __init__(self, faults: Sequence[SensorFault] = (), seed: int = 0):
        if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
                and seed >= 0):
            raise ValueError(f'seed: must be an integer >= 0, got {seed!r}')
        faults = tuple(faults)
        for i, f in enumerate(faults):
            if not isinstance(f, SensorFault):
                raise ValueError(f'faults[{i}]: must be a SensorFault, got {type(f).__name__}')
            f.validate(f'faults[{i}]')
        self.faults = faults
        self.seed = int(seed)
        bounds = sorted({f.start for f in faults} | {f.end for f in faults
                                                     if math.isfinite(f.end)})
        # One plan per interval [bounds[k-1], bounds[k]) (k = 0 .. len(bounds)); None if empty.
        plans = []
        for k in range(len(bounds) + 1):
            t_probe = bounds[k - 1] if k > 0 else -math.inf
            ids = [i for i, f in enumerate(faults) if f.start <= t_probe < f.end]
            plans.append(_Plan(faults, ids) if ids else None)
        sf, si, self._max_noise = K.pack_sensor_plans(bounds, plans, len(faults))
        # a refill keeps the unused tail (< max_noise values) and adds whole blocks
        self._block = _NOISE_BLOCK
        n_blocks = -(-self._max_noise // self._block)
        noise = np.zeros(max(self._max_noise - 1, 0) + n_blocks * self._block)
        self.jit_args = (sf, si, noise)
        self.reset()

    def reset(self) -> None:
        """Restore the initial state: fresh default_rng(seed), empty stuck memory."""
        self.rng = np.random.default_rng(self.seed)
        K.reset_sensor(*self.jit_args[:2])

    def event(self, code: int) -> None:
        """What the kernel asked for (motor_kernel.EV_*) before it can compute the sample:
        more noise (the block refilled in place, unused values first), or a NaN time."""
        if code == K.EV_NOISE:
            _, si, buf = self.jit_args
            i, n = int(si[K.SI_NIDX]), int(si[K.SI_NLEN])
            buf[:n - i] = buf[i:n]
            n -= i
            while n < self._max_noise:
                buf[n:n + self._block] = self.rng.standard_normal(self._block)
                n += self._block
            si[K.SI_NIDX], si[K.SI_NLEN] = 0, n
        elif code == K.EV_NAN_TIME:
            raise ValueError('t: must not be NaN')
        else:
            raise RuntimeError(f'fault injector: unknown kernel event {code}')

    # -- public ------------------------------------------------------------------------------
    def measure(self, t: float, i_alpha: float, i_beta: float) -> Tuple[float, float]:
        """Measured (i_alpha, i_beta) at sample time t (paper eq. 6-7 + sensor faults).

        With no active fault the inputs are returned unchanged (same objects, bitwise).
        """
        sf, si, noise = self.jit_args
        code = K.sensor_measure(t, i_alpha, i_beta, sf, si, noise)
        while code:
            self.event(code)
            code = K.sensor_measure(t, i_alpha, i_beta, sf, si, noise)
        if K.plan_field(si, K.PL_KIND) == K.KIND_NONE:
            return i_alpha, i_beta
        m_alpha, m_beta = sf[K.SF_MA:K.SF_MB + 1].tolist()
        return m_alpha, m_beta

    def last_error(self) -> Tuple[float, float, float, float, float]:
        """Injected error of the last measure(): (e_alpha, e_beta, e_a, e_b, e_c), meas - true.

        Not in the paper; for recording ground truth. Zeros before the first call.
        """
        sf, si, _ = self.jit_args
        return tuple(sf[K.SF_E:K.SF_E + 5].tolist()) if si[K.SI_REC] else _ZERO_ERR

    def truth(self, t: float, i_alpha: float, i_beta: float) -> dict:
        """Ground truth of the sensor corruption at t, for recording (not in the paper).

        If (t, i_alpha, i_beta) equal the arguments of the last measure() call, that
        measurement is reported (no new noise is drawn, stuck memory untouched); otherwise
        truth() performs the measurement itself (it then replaces measure() for this sample).
        Keys: 'i_alpha_meas', 'i_beta_meas', errors 'alpha', 'beta', 'a', 'b', 'c'
        (measured - true, A) and 'n_active' (number of active sensor faults).
        """
        sf, si, _ = self.jit_args
        if not (si[K.SI_REC] and sf[K.SF_T] == t and sf[K.SF_IA] == i_alpha
                and sf[K.SF_IB] == i_beta):
            self.measure(t, i_alpha, i_beta)
        m_alpha, m_beta = sf[K.SF_MA:K.SF_MB + 1].tolist()
        e = sf[K.SF_E:K.SF_E + 5].tolist()
        return {'i_alpha_meas': m_alpha, 'i_beta_meas': m_beta,
                'alpha': e[0], 'beta': e[1], 'a': e[2], 'b': e[3], 'c': e[4],
                'n_active': K.plan_field(si, K.PL_NACT)}

    def active_faults(self, t: float) -> Tuple[int, ...]:
        """Indices of the faults active at t (start <= t < end)."""
        return tuple(i for i, f in enumerate(self.faults) if f.start <= t < f.end)


# --------------------------------------------------------------------------------------------
# Dynamics fault f_s (paper eq. 1)
# --------------------------------------------------------------------------------------------
def dynamics_fault(faults: Sequence[DynamicsFault], t: float) -> Tuple[float, float]:
    """(f_s1, f_s2) in A/s at t: sum over active faults of the eq. 7 waveform (paper eq. 1).

    Plain reference implementation; in a hot loop use :class:`DynamicsFaultSource`.
    """
    f1 = f2 = 0.0
    for f in faults:
        a, b = f.value(t)
        f1 += a
        f2 += b
    return f1, f2


class DynamicsFaultSource:
    """Fast evaluator of paper eq. 1's f_s = [f_s1, f_s2] (A/s) for a list of DynamicsFault.

    ``source(t)`` returns ``(f_s1, f_s2)``; (0.0, 0.0) when no fault is active. Same result as
    :func:`dynamics_fault` (same summation order), compiled
    (:func:`.motor_kernel.dynamics_value` on ``jit_args``, also called by the plant's and
    the injector's kernels).
    """

    def __init__(self, faults: Sequence[DynamicsFault] = ()):
        faults = tuple(faults)
        for i, f in enumerate(faults):
            if not isinstance(f, DynamicsFault):
                raise ValueError(f'faults[{i}]: must be a DynamicsFault, got {type(f).__name__}')
            f.validate(f'faults[{i}]')
        self.faults = faults
        bounds = sorted({f.start for f in faults} | {f.end for f in faults
                                                     if math.isfinite(f.end)})
        sets = []
        for k in range(len(bounds) + 1):
            t_probe = bounds[k - 1] if k > 0 else -math.inf
            sets.append([i for i, f in enumerate(faults) if f.start <= t_probe < f.end])
        # per fault, its components, so the summation order equals dynamics_fault()
        comps = [[(TWO_PI * c.frequency_hz, c.amplitude, c.phase) for c in f.components]
                 for f in faults]
        self.jit_args = K.pack_dynamics(bounds, sets, comps)

    def __call__(self, t: float) -> Tuple[float, float]:
        if math.isnan(t):
            raise ValueError('t: must not be NaN')
        return K.dynamics_value(t, *self.jit_args)


# --------------------------------------------------------------------------------------------
# Parsing from YAML-like dicts
# --------------------------------------------------------------------------------------------
def _num(v, key: str, allow_inf: bool = False) -> float:
    if allow_inf and (v is None or (isinstance(v, str)
                                    and v.strip().lower() in ('inf', '+inf', 'infinity'))):
        return math.inf
    if not _is_real(v):
        raise ValueError(f'{key}: must be a number, got {v!r}')
    v = float(v)
    if math.isnan(v) or (not allow_inf and not math.isfinite(v)):
        raise ValueError(f'{key}: must be a finite number, got {v!r}')
    return v


def _check_mapping(d, prefix: str, allowed) -> None:
    if not isinstance(d, dict):
        raise ValueError(f'{prefix}: must be a mapping, got {type(d).__name__}')
    for key in d:
        if key not in allowed:
            raise ValueError(f'{prefix}.{key}: unknown key')


def _parse_components(items, prefix: str) -> Tuple[HarmonicComponent, ...]:
    if not isinstance(items, (list, tuple)) or len(items) == 0:
        raise ValueError(f'{prefix}: must be a non-empty list of '
                         f'{{frequency_hz, amplitude, phase}}, got {items!r}')
    out = []
    for k, d in enumerate(items):
        p = f'{prefix}[{k}]'
        _check_mapping(d, p, _COMPONENT_KEYS)
        for key in ('frequency_hz', 'amplitude'):
            if key not in d:
                raise ValueError(f'{p}.{key}: missing required key')
        out.append(HarmonicComponent(
            frequency_hz=_num(d['frequency_hz'], f'{p}.frequency_hz'),
            amplitude=_num(d['amplitude'], f'{p}.amplitude'),
            phase=_num(d.get('phase', 0.0), f'{p}.phase')))
    return tuple(out)


def _fault_keys(cls) -> tuple:
    return ('type',) + tuple(f.name for f in dataclasses.fields(cls))


def parse_sensor_faults(items, prefix: str = 'faults.sensor') -> Tuple[SensorFault, ...]:
    """Build validated sensor faults from a list of dicts (YAML), naming offending keys.

    Each dict: ``type`` (a key of SENSOR_FAULTS), ``channel``, ``start`` (required), ``end``
    (optional; None, .inf or 'inf' mean never), plus the type's own keys (its class's fields:
    harmonic ``components``, a list of ``{frequency_hz, amplitude, phase}``; offset ``bias``;
    gain ``gain_error``; stuck ``value`` (optional); noise ``std``). The numbers are read here,
    the object is made by the scenario builder (imftc_common.scenario.build), which checks the
    keys against the class and validates it. None/empty list -> no faults. Not in the paper.
    """
    from imftc_common.scenario import build
    if items is None:
        return ()
    if not isinstance(items, (list, tuple)):
        raise ValueError(f'{prefix}: must be a list, got {type(items).__name__}')
    every_key = {k for c in SENSOR_FAULTS.values() for k in _fault_keys(c)}
    out = []
    for i, d in enumerate(items):
        p = f'{prefix}[{i}]'
        _check_mapping(d, p, every_key)
        for key in ('type', 'channel', 'start'):
            if key not in d:
                raise ValueError(f'{p}.{key}: missing required key')
        cls = SENSOR_FAULTS.get(d['type'])
        if cls is None:
            raise ValueError(f'{p}.type: unknown sensor fault type {d["type"]!r}; '
                             f'expected one of {tuple(SENSOR_FAULTS)}')
        for key in d:
            if key not in _fault_keys(cls):
                raise ValueError(f'{p}.{key}: not valid for type {cls.type!r}')
        for key in cls.REQUIRED:
            if key not in d:
                raise ValueError(f'{p}.{key}: missing required key for type {cls.type!r}')
        kw = {k: v for k, v in d.items() if k != 'type'}
        kw['start'] = _num(d['start'], f'{p}.start')
        kw['end'] = _num(d.get('end'), f'{p}.end', allow_inf=True)
        for key in ('bias', 'gain_error', 'std'):
            if key in d:
                kw[key] = _num(d[key], f'{p}.{key}')
        if 'components' in d:
            kw['components'] = _parse_components(d['components'], f'{p}.components')
        if d.get('value') is not None:
            kw['value'] = _num(d['value'], f'{p}.value')
        out.append(build(cls, kw, p))
    return tuple(out)


def parse_dynamics_faults(items, prefix: str = 'faults.dynamics') -> Tuple[DynamicsFault, ...]:
    """Build validated DynamicsFaults (paper eq. 1 f_s) from a list of dicts (YAML).

    Each dict: ``components`` and ``start`` (required), ``end`` (optional), ``type``
    (optional, must be 'dynamics_harmonic'). Component amplitudes are in A/s.
    """
    if items is None:
        return ()
    if not isinstance(items, (list, tuple)):
        raise ValueError(f'{prefix}: must be a list, got {type(items).__name__}')
    out = []
    for i, d in enumerate(items):
        p = f'{prefix}[{i}]'
        _check_mapping(d, p, _DYNAMICS_KEYS)
        if d.get('type', DYNAMICS_FAULT_TYPE) != DYNAMICS_FAULT_TYPE:
            raise ValueError(f'{p}.type: unknown dynamics fault type {d["type"]!r}; '
                             f'expected {DYNAMICS_FAULT_TYPE!r}')
        for key in ('components', 'start'):
            if key not in d:
                raise ValueError(f'{p}.{key}: missing required key')
        f = DynamicsFault(components=_parse_components(d['components'], f'{p}.components'),
                          start=_num(d['start'], f'{p}.start'),
                          end=_num(d.get('end'), f'{p}.end', allow_inf=True))
        f.validate(p)
        out.append(f)
    return tuple(out)
