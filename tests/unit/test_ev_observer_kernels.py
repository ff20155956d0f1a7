"""The EV and observer stage kernels (issue 9 item 5) through their stages.

* ``jit_step`` called directly on COPIES of a stage's arrays gives bitwise the outputs of the
  stage's ``step()`` over a few thousand steps (the fused loop's calling convention against the
  path the nodes and the simulator take), on inputs recorded from a closed-loop run of the
  paper scenario; the observer's FTC inputs are overwritten in windows so that every branch
  of the stage kernel runs: FTC detected (resistance factor held), each of the three phase
  sensors isolated (two-sensor current), measurement / dynamics-fault corrections.
* The constant-torque load model (dol_start.yaml) through the EV kernel.
* The compiled resistance adaptation is bitwise the Python law it replaced.
"""
from __future__ import annotations

import copy
import math
import os

import numpy as np
import pytest

from imftc_bringup.scenario import load
from imftc_common import contract as C

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCEN = os.path.join(ROOT, 'ros_ws', 'scenarios')
N_STEPS = 4000          # 0.8 s of paper.yaml: flux build-up, standstill, start of the ramp


@pytest.fixture(scope='module')
def paper():
    return load(os.path.join(SCEN, 'paper.yaml'))


@pytest.fixture(scope='module')
def inputs(paper):
    from imftc_bringup.bench_stages import record_inputs
    # (state, meas, volt(k-1), ftc(k-1)) per step: the EV and observer stages' inputs
    return [r[:4] for r in record_inputs(paper, 'ekf', N_STEPS)]


def _arrays(vals):
    return np.array(vals, dtype=float)


def test_ev_kernel_on_copies_equals_step(paper, inputs):
    from imftc_ev import ev_kernel as K
    from imftc_ev.stages import EVStage
    st, ref = EVStage(paper), EVStage(paper)
    args = copy.deepcopy(ref.jit_args)
    load_, ev, rf = (np.zeros(len(t.fields)) for t in (C.LOAD_TORQUE, C.EV_STATE,
                                                         C.REFERENCE))
    V_max = 0.0
    for k, row in enumerate(inputs):
        got = st.step(k, row[0])
        ref.jit_step(k, _arrays(row[0]), load_, ev, rf, *args)
        assert got == (tuple(load_.tolist()), tuple(ev.tolist()), tuple(rf.tolist())), k
        V_max = max(V_max, got[1][C.EV_STATE.idx.V_v])
    # the vehicle has started to move (the ramp begins at 0.5 s): the tyre/road branch ran
    assert V_max > 0.0
    assert st.vehicle.V_v == args[-1][K.S_V_V] and st.vehicle.T_L == got[0][C.LOAD_TORQUE.idx.T_L]


def test_ev_constant_torque_load():
    from imftc_ev.stages import EVStage
    scn = load(os.path.join(SCEN, 'dol_start.yaml'))
    st = EVStage(scn)
    assert st.vehicle is None
    state = [0.0] * len(C.MOTOR_STATE.fields)
    for k in (0, 1, 1000):
        load_, ev, rf = st.step(k, state)
        assert load_ == (float(scn.load.torque),) and ev == (0.0,) * len(C.EV_STATE.fields)
        assert rf == st.driver.reference(k * scn.run.Ts)


def _ftc_rows(inputs):
    """The recorded FTC inputs with windows forcing every branch of the observer stage."""
    F = C.FTC.idx
    rng = np.random.default_rng(4)
    rows = []
    for k, (_s, meas, volt, ftc) in enumerate(inputs):
        f = list(ftc)
        if 1500 <= k < 1800:                       # detected: resistance factor held
            f[F.detected] = 1.0
            f[F.f_next_alpha], f[F.f_next_beta] = rng.normal(0, 0.05, 2)
            f[F.d_next_alpha], f[F.d_next_beta] = rng.normal(0, 5.0, 2)
        elif 2000 <= k < 2600:                     # phase a, b, c isolated, 200 steps each
            f[F.detected] = 1.0
            f[F.phase] = float(1 + (k - 2000) // 200)
        rows.append((meas, volt, tuple(f)))
    return rows


@pytest.mark.parametrize('name', ['lo', 'ekf'])
def test_observer_kernel_on_copies_equals_step(paper, inputs, name):
    from imftc_observers.stages import ObserverStage
    st, ref = ObserverStage(paper, name), ObserverStage(paper, name)
    assert st.jit_step is not None
    args = copy.deepcopy(ref.jit_args)
    est = np.zeros(len(C.ESTIMATE.fields))
    kappa = []
    for k, (meas, volt, ftc) in enumerate(_ftc_rows(inputs)):
        got = st.step(meas, volt, ftc)
        ref.jit_step(_arrays(meas), _arrays(volt), _arrays(ftc), est, *args)
        assert got == tuple(est.tolist()), k
        kappa.append(st.obs.r_factor)
    o = st.obs
    assert o.k == len(inputs)
    E = C.ESTIMATE.idx
    assert (got[E.i_s_alpha], got[E.i_s_beta], got[E.phi_r_alpha], got[E.phi_r_beta],
            got[E.omega]) == tuple(o.x_hat)
    assert (got[E.i_pred_alpha], got[E.i_pred_beta]) == o.i_pred
    # paper.yaml (LO gamma_r, EKF joint q_r): kappa adapts before the hold window and is
    # frozen inside it
    assert kappa[1499] != 1.0
    assert len(set(kappa[1500:1800])) == 1
    assert math.isfinite(o.x_hat[4])


def test_observer_reset_reaches_the_kernel_state(paper, inputs):
    """Bumpless swap: ObserverStage.reset writes the arrays the kernel runs on, so the next
    step continues from the given estimate exactly as a separate observer reset to it."""
    from imftc_observers.base import make_observer
    from imftc_observers.stages import ObserverStage
    E, M, V = C.ESTIMATE.idx, C.CURRENT_MEASURED.idx, C.VOLTAGE.idx
    for name in ('lo', 'ekf'):
        st = ObserverStage(paper, name)
        for meas, volt, ftc in _ftc_rows(inputs)[:1700]:     # into the hold window
            st.step(meas, volt, ftc)
        x0 = [1.5, -0.2, 0.7, 0.1, 42.0]
        est = [0.0] * len(C.ESTIMATE.fields)
        for f, v in zip(('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega'), x0):
            est[getattr(E, f)] = v
        st.reset(tuple(est))
        assert st.obs.x_hat == x0 and st.obs.k == 0
        twin = make_observer(name, paper.drive_model, paper.run.Ts, paper.observers[name])
        twin.reset(x0)
        if name == 'ekf':        # the EKF keeps its resistance factor through a reset
            if twin._joint:      # joint kappa (q_r in paper.yaml): the state x[5]
                twin._x[5] = st.obs.r_factor
            else:
                from imftc_observers import stage_kernel as SK
                SK.ekf_set_r_factor(twin._kc, twin._r, st.obs.r_factor)
        meas, volt, _ = inputs[1800][1:]
        out = st.step(meas, volt, (0.0,) * len(C.FTC.fields))
        twin.step(meas[M.i_alpha], meas[M.i_beta], volt[V.u_alpha], volt[V.u_beta])
        assert (out[E.i_s_alpha], out[E.i_s_beta], out[E.phi_r_alpha], out[E.phi_r_beta],
                out[E.omega]) == tuple(twin.x_hat)
        assert st.obs.k == 1


def _resistance_step_python(kappa, e, i_pred, phi_pred, omega, c, rate, lo, hi):
    """The pre-kernel Python law (base.resistance_step as it was written)."""
    if omega * c.k_T * (phi_pred.real * i_pred.imag - phi_pred.imag * i_pred.real) < -1.0:
        return kappa
    g = c.a1 * i_pred + c.a2 * phi_pred
    kappa += rate * (e.real * g.real + e.imag * g.imag) / (g.real * g.real + g.imag * g.imag
                                                           + 100.0)
    return lo if kappa < lo else hi if kappa > hi else kappa


def test_resistance_step_bitwise_equals_python():
    from imftc_common.motor_params import MotorParams
    from imftc_observers.base import resistance_step
    c = MotorParams().coefficients()
    rng = np.random.default_rng(9)
    frozen = 0
    for _ in range(3000):
        kap = rng.uniform(0.4, 3.2)
        e, ip, pp = (complex(*rng.normal(0, s, 2)) for s in (0.3, 5.0, 0.8))
        w = rng.normal(0, 100)
        args = (kap, e, ip, pp, w, c, rng.uniform(0, 0.05), 0.5, 3.0)
        want = _resistance_step_python(*args)
        frozen += want == kap
        assert resistance_step(*args) == want
    assert 0 < frozen < 3000            # both branches (regenerating: frozen) were taken


@pytest.mark.parametrize('name', ['lo', 'ekf'])
def test_kernels_as_arguments_of_a_compiled_loop(paper, inputs, name):
    """The kernels called from one njit loop (as first-class functions; fused.py calls them
    as globals, tests/unit/test_fused.py), with row views of 2-D arrays as the topic arrays,
    give bitwise the values of the stages' step()."""
    from numba import njit
    from imftc_ev.stages import EVStage
    from imftc_observers.stages import ObserverStage

    @njit
    def loop(ev_step, eargs, obs_step, oargs, S, M, V, F, load_, ev, ref, est):
        for k in range(S.shape[0]):
            ev_step(k, S[k], load_[k], ev[k], ref[k], *eargs)
            obs_step(M[k], V[k], F[k], est[k], *oargs)

    rows = inputs[:1000]
    S, M, V, F = (np.array([r[j] for r in rows]) for j in range(4))
    n = len(rows)
    out = [np.zeros((n, len(t.fields))) for t in (C.LOAD_TORQUE, C.EV_STATE, C.REFERENCE,
                                                   C.ESTIMATE)]
    e1, o1 = EVStage(paper), ObserverStage(paper, name)
    loop(e1.jit_step, e1.jit_args, o1.jit_step, o1.jit_args, S, M, V, F, *out)
    e2, o2 = EVStage(paper), ObserverStage(paper, name)
    for k, r in enumerate(rows):
        got = e2.step(k, r[0]) + (o2.step(r[1], r[2], r[3]),)
        assert got == tuple(tuple(a[k].tolist()) for a in out), k
    assert o1.obs.x_hat == o2.obs.x_hat and o1.obs.r_factor == o2.obs.r_factor
