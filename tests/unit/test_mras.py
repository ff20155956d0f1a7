"""The rotor-flux MRAS speed estimator (Schauder 1992), on the open-loop plant of the observer
tests: 311 V / 50 Hz, 200 V / 35 Hz, reverse rotation, each with a 5 N.m load step at 1 s.

Wired through the observer registry (imftc_observers.registry: its OBSERVER entry point);
tests/graph/test_mras_graph.py runs it in the graph. The bounds below are what this estimator
can do on nominal parameters and exact (noise-free) currents, with the reasons in each test.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from test_observers import K0, KL, MOTOR, SCENARIOS, TS, run, simulate

from imftc_observers.mras import MRASObserver, MRASParams


@pytest.mark.parametrize('key', sorted(SCENARIOS))
def test_speed_and_flux_converge_from_a_wrong_speed_and_through_a_load_step(key):
    V, f, _ = SCENARIOS[key]
    X, U, Y = simulate(V, f, T_L=5.0 if f > 0 else -5.0)
    obs = MRASObserver(MOTOR, TS)
    x0 = list(X[K0, :5])
    x0[4] *= 0.8                                        # 20 % speed error at the start
    E, _, _ = run(obs, U, Y, K0, x0)
    Xt = X[K0 + 1:]
    we = np.abs(E[:, 4] - Xt[:, 4])
    # loop bandwidth 200 rad/s: a 20 % error is gone within ~5/200 s; the high-pass on both
    # fluxes (omega_c = 5 rad/s) leaves a start transient that dies with it: 0.3 s for both.
    # Measured worst error 0.05 % of the speed before the load step, 0.06 % from 0.3 s after it (bounds
    # 0.5 %: the noise-free plant; the speed itself dips and recovers over ~0.2 s after the step).
    settled = int(0.3 / TS)
    before_load = slice(settled, KL - K0 - 1)
    assert we[before_load].max() < 0.005 * abs(Xt[before_load, 4]).mean(), we[before_load].max()
    after = slice(KL - K0 - 1 + settled, None)
    assert we[after].max() < 0.005 * abs(Xt[after, 4]).mean(), we[after].max()
    # The published flux is the voltage model above omega_c (module docstring), which does not
    # carry the speed lag: measured 0.06-0.08 % of |phi_r| from 0.3 s after the step, 0.05-0.06 %
    # at the end (bounds 0.3 %, 0.2 %).
    fe = np.hypot(E[:, 2] - Xt[:, 2], E[:, 3] - Xt[:, 3]) / np.hypot(Xt[:, 2], Xt[:, 3])
    assert fe[after].max() < 0.003, fe[after].max()
    assert fe[-500:].max() < 0.002, fe[-500:].max()


def test_residual_contract_prediction_matches_the_plant():
    """i_pred is a one-step prediction through the full model: with the true state it is within
    the plant's own RK4 error (n_sub = 2 against the observer's one-step map: < 1 mA)."""
    X, U, Y = simulate()
    obs = MRASObserver(MOTOR, TS)
    obs.reset(list(X[K0, :5]))
    worst = 0.0
    for k in range(K0 + 1, K0 + 200):
        obs.step(Y[k, 0], Y[k, 1], U[k, 0], U[k, 1])
        worst = max(worst, math.hypot(*obs.innovation))
    assert worst < 1e-3, worst


def test_reset_is_bumpless_and_parameters_are_validated():
    X, U, Y = simulate()
    obs = MRASObserver(MOTOR, TS)
    E, _, _ = run(obs, U, Y, K0, list(X[K0, :5]))
    # started from the true state, the speed moves less than 0.5 % in the first 50 ms
    w = np.abs(E[:250, 4] - X[K0 + 1:K0 + 251, 4])
    assert w.max() < 0.005 * X[K0, 4], w.max()
    for bad in (dict(omega_b=0.0), dict(omega_c=-1.0), dict(phi_min=float('nan'))):
        with pytest.raises(ValueError, match=f'observers.mras.{next(iter(bad))}'):
            MRASParams(**bad).validate()


def test_registered_and_configured_from_the_scenario():
    """The registry builds it from the scenario's observers.mras section; a bad value there is a
    one-line error naming the key (as for the LO's and the EKF's)."""
    from imftc_bringup.scenario import ScenarioError, parse
    from imftc_observers.base import make_observer
    base = {'scenario': {'name': 'case', 'duration': 1.0, 'Ts': 2.0e-4}}
    scn = parse({**base, 'observers': {'mras': {'omega_b': 80.0}}}, 'x.yaml')
    obs = make_observer('mras', scn.drive_model, scn.run.Ts, scn.observers['mras'])
    assert isinstance(obs, MRASObserver) and obs.Kp == 80.0 / 2
    assert parse(base, 'x.yaml').observers['mras'] == MRASParams()
    with pytest.raises(ScenarioError,
                       match=r'^x\.yaml: observers\.mras\.omega_c: must be a finite'):
        parse({**base, 'observers': {'mras': {'omega_c': -1.0}}}, 'x.yaml')


@pytest.mark.parametrize('T_L, bound', [(0.0, 0.005), (5.0, 0.012), (10.0, 0.06)])
def test_speed_loop_keeps_its_gain_under_load(T_L, bound):
    """The slip-compensated error (module docstring) keeps the loop gain p dw Tr at any load.

    311 V / 50 Hz loaded from the start (10 N.m is twice rated: 115 rad/s, w_sl Tr ~ 2), 10 %
    speed error at the start: the largest error from 0.2 s on, relative to the initial one,
    measured 0.0022 / 0.0072 / 0.039 (bounds ~1.6x). Schauder's bare cross product Im(dlt), whose
    gain falls as 1 / (1 + (w_sl Tr)^2), measured 0.0022 / 0.018 / 0.51 (omega_b = 60:
    0.0014 / 0.079 / 2.5, diverging at 10 N.m)."""
    X, U, Y = simulate(311.0, 50.0, T=1.0, t_load=0.0, T_L=T_L)
    obs = MRASObserver(MOTOR, TS)
    x0 = list(X[K0, :5])
    x0[4] *= 0.9
    E, _, _ = run(obs, U, Y, K0, x0)
    e = np.abs(E[:, 4] - X[K0 + 1:, 4]) / (0.1 * X[K0, 4])
    assert e[int(0.2 / TS):].max() < bound, e[int(0.2 / TS):].max()
