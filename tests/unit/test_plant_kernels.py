"""The plant and fault-injector stage kernels (imftc_plant.motor_kernel).

What the fused closed loop relies on (docs/performance.md): the bare kernels (`jit_state`,
`jit_advance`, `jit_step` + `event`) on the stage's arrays and on topic value arrays give,
bitwise, what the stages' Python API gives, and the stage still equals the readable reference
(InductionMotor + ParameterChange.factors + faults.dynamics_fault). Every comparison here is
exact: the kernels keep the operation order (numba without fastmath), and a last-bit
difference would change every bag.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import pytest

from imftc_bringup.scenario import load
from imftc_common import contract as C
from imftc_plant import faults
from imftc_plant import motor_kernel as MK
from imftc_plant.faults import (DropoutFault, DynamicsFault, GainFault, HarmonicComponent,
                                HarmonicFault, NoiseFault, OffsetFault, SensorFaultInjector,
                                StuckFault, dynamics_fault)
from imftc_plant.motor import InductionMotor, clarke, inverse_clarke
from imftc_plant.schema import ParameterChange
from imftc_plant.stages import InjectorStage, PlantStage

SMOKE = load(pathlib.Path(__file__).resolve().parents[2] / 'ros_ws' / 'scenarios' / 'smoke.yaml')
TS = SMOKE.run.Ts
N = 4000                                   # 0.8 s: every window below opens and closes


def _bits(values) -> bytes:
    return np.asarray(values, dtype=float).tobytes()


def _drive(k):
    """Open-loop V/f drive (25 Hz, 200 V) and a small load: the machine accelerates."""
    w = 2 * math.pi * 25.0 * k * TS
    return 200.0 * math.cos(w), 200.0 * math.sin(w), 0.5


def _plant_scenario():
    return dataclasses.replace(
        SMOKE,
        parameter_change=ParameterChange(start=0.2, end=0.5, Rs_factor=1.5, Rr_factor=1.3),
        dynamics_faults=(
            DynamicsFault((HarmonicComponent(15.0, 300.0, 0.2),
                           HarmonicComponent(-35.0, 150.0)), 0.3, 0.6),
            DynamicsFault((HarmonicComponent(5.0, 100.0),), 0.45)))


def test_plant_stage_equals_reference_model():
    """PlantStage (compiled) == InductionMotor with the Rs/Rr factors of t_k and f_s(t_k)."""
    scn = _plant_scenario()
    st = PlantStage(scn)
    ref = InductionMotor(scn.drive_model, scn.run.n_sub)
    ch = scn.parameter_change
    ref.set_resistance_factors(*ch.factors(0.0))
    n_changed = n_fs = 0
    for k in range(N):
        x, c = ref.x, ref.coeffs
        named = dict(zip(('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega', 'theta'),
                         x), torque_e=ref.torque_e(), Rs=c.Rs, Rr=c.Rr)
        assert _bits(st.state_values()) == _bits([named[f] for f in C.MOTOR_STATE.fields]), k
        f1, f2 = dynamics_fault(scn.dynamics_faults, k * TS)
        u_a, u_b, T_L = _drive(k)
        ref.step(u_a, u_b, T_L, TS, f1, f2)
        ref.set_resistance_factors(*ch.factors((k + 1) * TS))
        st.advance(k, u_a, u_b, T_L)
        n_changed += c.Rs != scn.drive_model.Rs
        n_fs += f1 != 0.0
    # the run covered both resistance rows and the dynamics fault, on a moving machine
    assert n_changed == sum(ch.start <= k * TS < ch.end for k in range(N)) > 1000
    assert n_fs == sum(any(f.active(k * TS) for f in scn.dynamics_faults) for k in range(N))
    assert 0 < n_fs < N
    assert ref.x[4] > 20.0


def test_plant_jit_entry_points_on_array_copies_equal_python_api():
    """jit_state / jit_advance on copies of the stage's arrays, fed with topic value arrays
    (fields other than the ones the plant reads are NaN: a wrong position would show)."""
    scn = _plant_scenario()
    st = PlantStage(scn)
    args = tuple(a.copy() for a in st.jit_args)
    volt = np.full(len(C.VOLTAGE.fields), math.nan)
    load_ = np.full(len(C.LOAD_TORQUE.fields), math.nan)
    out = np.empty(len(C.MOTOR_STATE.fields))
    for k in range(N):
        st.jit_state(out, *args)
        assert _bits(st.state_values()) == _bits(out), k
        u_a, u_b, T_L = _drive(k)
        volt[C.VOLTAGE.idx.u_alpha], volt[C.VOLTAGE.idx.u_beta] = u_a, u_b
        load_[C.LOAD_TORQUE.idx.T_L] = T_L
        st.jit_advance(k, volt, load_, *args)
        st.advance(k, u_a, u_b, T_L)
    assert np.isfinite(out).all() and out[C.MOTOR_STATE.idx.omega] > 20.0


def _injector_scenario():
    """Every branch of the chain: no fault, alpha-beta only, the per-phase chain with every
    type (stuck held and at a value, dropout after stuck on one phase), noise on all phases,
    and a dynamics fault for the truth."""
    ab = (HarmonicComponent(15.0, 0.6), HarmonicComponent(35.0, 0.4, 0.5))
    sensor = (
        HarmonicFault('alpha_beta', 0.01, 0.7, components=ab),
        NoiseFault('a', 0.02, 0.75, std=0.05),
        NoiseFault('b', 0.1, 0.6, std=0.03),
        NoiseFault('c', 0.2, 0.72, std=0.02),
        HarmonicFault('b', 0.15, 0.35, components=(HarmonicComponent(-40.0, 0.3, 1.0),)),
        OffsetFault('a', 0.25, 0.45, bias=0.3),
        GainFault('c', 0.3, 0.5, gain_error=0.1),
        GainFault('c', 0.32, 0.5, gain_error=-0.05),
        StuckFault('a', 0.4, 0.5),
        StuckFault('b', 0.52, 0.56, value=1.5),
        DropoutFault('b', 0.53, 0.54),
        DropoutFault('c', 0.55, 0.58))
    dyn = (DynamicsFault((HarmonicComponent(15.0, 300.0),), 0.3, 0.6),)
    return dataclasses.replace(SMOKE, sensor_faults=sensor, dynamics_faults=dyn)


def _currents(k):
    w = 2 * math.pi * 50.0 * k * TS
    return 6.0 * math.cos(w + 0.3), 6.0 * math.sin(w + 0.3)


def test_injector_jit_step_equals_step_with_any_noise_block(monkeypatch):
    """The bare jit_step + event loop of the fused loop == InjectorStage.step, bitwise, here
    with a noise block of 5 values (a refill every ~2 samples, the unused tail kept) against
    the default block: the generator's stream does not depend on the block size."""
    scn = _injector_scenario()
    py = InjectorStage(scn)
    with monkeypatch.context() as m:
        m.setattr(faults, '_NOISE_BLOCK', 5)
        jit = InjectorStage(scn)
    state = np.full(len(C.MOTOR_STATE.fields), math.nan)
    meas = np.empty(len(C.CURRENT_MEASURED.fields))
    truth = np.empty(len(C.FAULT_TRUTH.fields))
    kinds, events = set(), {'py': 0, 'jit': 0}
    py_event = py.event

    def counted(code):
        events['py'] += 1
        py_event(code)

    py.event = counted
    for k in range(N):
        i_a, i_b = _currents(k)
        state[C.MOTOR_STATE.idx.i_s_alpha], state[C.MOTOR_STATE.idx.i_s_beta] = i_a, i_b
        want = py.step(k, tuple(state.tolist()))
        code = jit.jit_step(k, state, meas, truth, *jit.jit_args)
        while code:
            events['jit'] += 1
            jit.event(code)
            code = jit.jit_step(k, state, meas, truth, *jit.jit_args)
        assert _bits(want[0]) == _bits(meas) and _bits(want[1]) == _bits(truth), k
        kinds.add(MK.plan_field(py.jit_args[1], MK.PL_KIND))
    assert kinds == {MK.KIND_NONE, MK.KIND_AB, MK.KIND_PHASE}
    # <= 3 draws per sample, < 12,000 in all: a single refill with the default block
    assert events['py'] == 1 and events['jit'] > 1000


def test_noise_stream_does_not_depend_on_how_it_is_drawn():
    """numpy's Generator.standard_normal (ziggurat on 64-bit words): n scalar draws, one call
    of n and calls in blocks give the same values, bit for bit (the injector's block size is
    therefore free, faults._NOISE_BLOCK)."""
    n = 5000
    one = np.random.default_rng(3).standard_normal(n)
    rng = np.random.default_rng(3)
    scalars = np.array([rng.standard_normal() for _ in range(n)])
    rng = np.random.default_rng(3)
    blocks = np.concatenate([rng.standard_normal(1024) for _ in range(5)])[:n]
    assert one.tobytes() == scalars.tobytes() == blocks.tobytes()


def test_injector_noise_is_the_generator_stream_in_fault_order():
    """With three noisy phases the k-th sample uses draws 3k, 3k+1, 3k+2 (list order)."""
    inj = SensorFaultInjector([NoiseFault(ch, 0.0, std=1.0) for ch in 'abc'], seed=9)
    z = np.random.default_rng(9).standard_normal(3 * 300)
    for k in range(300):
        inj.measure(k * TS, 0.0, 0.0)
        assert inj.last_error()[2:] == tuple(z[3 * k:3 * k + 3])


def test_clarke_kernels_bitwise_equal_motor_transforms():
    rng = np.random.default_rng(4)
    samples = [tuple(v) for v in rng.normal(0.0, 7.0, (2000, 3))]
    samples += [(-0.0, 0.0, -0.0), (1e-300, -1e-300, 5e-324), (math.inf, 1.0, 2.0)]
    for a, b, c in samples:
        assert _bits(MK._clarke(a, b, c)) == _bits(clarke(a, b, c))
        assert _bits(MK._inverse_clarke(a, b)) == _bits(inverse_clarke(a, b))


def test_nan_time_is_an_error_not_a_measurement():
    inj = SensorFaultInjector([OffsetFault('a', 0.0, bias=1.0)], seed=0)
    with pytest.raises(ValueError, match=r'^t: must not be NaN$'):
        inj.measure(math.nan, 1.0, 2.0)
    assert inj.last_error() == (0.0,) * 5                  # nothing recorded
    assert inj.measure(0.5, 1.0, 2.0) != (1.0, 2.0)        # and the injector still works
    with pytest.raises(ValueError, match=r'^t: must not be NaN$'):
        faults.DynamicsFaultSource()(math.nan)
