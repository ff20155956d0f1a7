"""Unit tests of the state observers (paper section 4: LO eq. 31-34, EKF eq. 35-38).

The plant is the project's InductionMotor (RK4, n_sub = 2, Ts = 200 us) driven OPEN LOOP by a
fixed balanced supply after a direct-on-line (DOL) start: 311 V / 50 Hz (rated), 200 V / 35 Hz,
and 311 V / -50 Hz (reverse rotation). The observers run on the NOMINAL parameters, which here
equal the plant's, so every remaining error is the observer's (discretisation, gains, noise).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from imftc_common.motor_params import MotorParams
from imftc_plant.motor import InductionMotor
from imftc_observers.base import Observer, make_observer
from imftc_observers.ekf import ExtendedKalmanFilter, ekf_model
from imftc_observers.luenberger import LOParams, LuenbergerObserver, lo_gains
from imftc_observers.registry import observer_types

MOTOR = MotorParams()
COEF = MOTOR.coefficients()
TS = 200e-6
T_START = 0.6          # the DOL start has settled (speed within 0.01 % of its final value)
T_LOAD = 1.0           # 5 N.m load step (rated torque of the 1 kW machine)
T_END = 1.6
K0 = int(round(T_START / TS))
KL = int(round(T_LOAD / TS))


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def simulate(V=311.0, f=50.0, T=T_END, t_load=T_LOAD, T_L=5.0, fs=(0.0, 0.0), noise=0.0,
             seed=0, motor=MOTOR, x0=None, theta0=0.0):
    """Open-loop plant run. Returns (X, U, Y): X[k] = state at t_{k+1}, produced from X[k-1] by
    the voltage U[k] held over [t_k, t_{k+1}]; Y[k] = X[k] currents + seeded noise."""
    plant = InductionMotor(motor, n_sub=2, x0=x0)
    rng = np.random.default_rng(seed)
    n = int(round(T / TS))
    X = np.empty((n, 6))
    U = np.empty((n, 2))
    th = theta0
    dth = 2.0 * math.pi * f * TS
    for k in range(n):
        ua, ub = V * math.cos(th), V * math.sin(th)
        th += dth
        X[k] = plant.step(ua, ub, T_L if k * TS >= t_load else 0.0, TS, fs[0], fs[1])
        U[k] = (ua, ub)
    Y = X[:, :2] + (noise * rng.standard_normal((n, 2)) if noise > 0 else 0.0)
    return X, U, Y


def run(obs: Observer, U, Y, k0, x0, d=(0.0, 0.0), collect=('x',)):
    """Reset obs to x0 at sample k0 (it then matches X[k0]) and step it to the end."""
    obs.reset(x0)
    xs, innov, nis = [], [], []
    for k in range(k0 + 1, len(Y)):
        obs.step(Y[k, 0], Y[k, 1], U[k, 0], U[k, 1], d[0], d[1])
        xs.append(obs.x_hat)
        if 'nu' in collect:
            innov.append(obs.innovation)
        if 'nis' in collect:
            nis.append(obs.nis)
    return np.array(xs), np.array(innov), np.array(nis)


def rel_errors(E, X):
    """Relative speed and rotor-flux (vector) errors of estimates E against truth X."""
    we = np.abs(E[:, 4] - X[:, 4]) / np.abs(X[:, 4])
    fe = np.hypot(E[:, 2] - X[:, 2], E[:, 3] - X[:, 3]) / np.hypot(X[:, 2], X[:, 3])
    return we, fe


def settle_time(err, tol):
    """Time after which err stays below tol for good (s)."""
    bad = np.nonzero(err >= tol)[0]
    return 0.0 if len(bad) == 0 else (bad[-1] + 1) * TS


def real_A(omega):
    """Real 4x4 model matrix of paper eq. 2 at mechanical speed omega (electrical p*omega)."""
    c, we = COEF, COEF.p * omega
    return np.array([[c.a1, 0, c.a2, c.a3 * we], [0, c.a1, -c.a3 * we, c.a2],
                     [c.a4, 0, c.a5, -we], [0, c.a4, we, c.a5]])


def match_eigs(a, b):
    """Max distance between two eigenvalue sets after greedy nearest matching."""
    b = list(b)
    worst = 0.0
    for x in a:
        j = int(np.argmin([abs(x - y) for y in b]))
        worst = max(worst, abs(x - b[j]) / max(abs(x), 1e-12))
        b.pop(j)
    return worst


SCENARIOS = {'311V_50Hz': (311.0, 50.0, 5.0), '200V_35Hz': (200.0, 35.0, 5.0),
             '311V_-50Hz': (311.0, -50.0, -5.0)}
_cache = {}


def scenario(key):
    if key not in _cache:
        V, f, TL = SCENARIOS[key]
        _cache[key] = simulate(V, f, T_L=TL)
    return _cache[key]


def wrong_start(X, Y, k0, dw):
    """The convergence test's initial estimate: measured current, ZERO flux, speed off by dw."""
    return [Y[k0, 0], Y[k0, 1], 0.0, 0.0, X[k0, 4] + dw]


# --------------------------------------------------------------------------------------------
# interface / factory / config
# --------------------------------------------------------------------------------------------
def test_make_observer_and_interface():
    lo = make_observer('lo', MOTOR, TS, None)
    ekf = make_observer('ekf', MOTOR, TS, {'r': [1e-4, 1e-4]})
    assert isinstance(lo, LuenbergerObserver) and isinstance(ekf, ExtendedKalmanFilter)
    assert (lo.name, ekf.name) == ('lo', 'ekf')
    assert ekf.params.r == (1e-4, 1e-4)
    assert make_observer('lo', MOTOR, TS, {'k': 1.5}).params.k == 1.5
    assert make_observer('lo', MOTOR, TS, {'Kp': 5.0}).params.Kp == 5.0     # flat mapping
    assert make_observer('lo', MOTOR, TS, LOParams(Ki=1.0)).params.Ki == 1.0
    for obs in (lo, ekf):
        assert isinstance(obs, Observer)
        assert len(obs.x_hat) == 5 and len(obs.i_pred) == 2 and len(obs.innovation) == 2
        obs.step(0.1, 0.0, 10.0, 0.0)
        obs.step(0.2, 0.0, 10.0, 0.0, 1.0, -1.0)
        assert all(math.isfinite(v) for v in obs.x_hat)
    for bad in ('xyz', 'LO', ''):
        with pytest.raises(ValueError) as exc:
            make_observer(bad, MOTOR, TS, None)
        # one line naming the bad name and every registered one (imftc_observers.registry)
        msg = str(exc.value)
        assert msg.startswith(f"observer: unknown observer '{bad}' (expected ") and '\n' not in msg
        assert all(f"'{n}'" in msg for n in observer_types())
        assert {'lo', 'ekf'} <= set(observer_types())


@pytest.mark.parametrize('name, cfg, key', [
    ('lo', {'k': 0.0}, 'observer.lo.k'),
    ('lo', {'Kp': -1.0}, 'observer.lo.Kp'),
    ('lo', {'Ki': float('nan')}, 'observer.lo.Ki'),
    ('lo', {'omega_max': 0.0}, 'observer.lo.omega_max'),
    ('lo', {'kp': 1.0}, 'observer.lo.kp'),
    ('ekf', {'q': (1.0, 1.0)}, 'observer.ekf.q'),
    ('ekf', {'q': (1.0, 1.0, 1.0, 1.0, -1.0)}, 'observer.ekf.q'),
    ('ekf', {'r': (1e-3, 0.0)}, 'observer.ekf.r'),
    ('ekf', {'p0': (1.0, 1.0, 1.0, 1.0, math.inf)}, 'observer.ekf.p0'),
    ('ekf', {'p_reset': 'abc'}, 'observer.ekf.p_reset'),
    ('ekf', {'R': (1.0, 1.0)}, 'observer.ekf.R'),
])
def test_config_validation_names_the_key(name, cfg, key):
    with pytest.raises(ValueError) as exc:
        make_observer(name, MOTOR, TS, cfg)
    assert str(exc.value).startswith(key + ':')


def test_bad_Ts_and_state_rejected():
    with pytest.raises(ValueError, match=r'^observer\.Ts:'):
        make_observer('lo', MOTOR, 0.0, None)
    obs = make_observer('ekf', MOTOR, TS, None)
    with pytest.raises(ValueError, match=r'^observer\.ekf\.x_hat:'):
        obs.reset([0.0, 0.0, 0.0, 0.0])


# --------------------------------------------------------------------------------------------
# LO gain: eigenvalue placement (paper eq. 32-33, corrected)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize('k', [1.2, 1.5, 2.0, 3.0])
@pytest.mark.parametrize('omega', [0.0, 10.0, 50.0, 157.0, -100.0, 300.0])
def test_lo_eigenvalues_are_k_times_motor_poles(k, omega):
    obs = LuenbergerObserver(MOTOR, TS, LOParams(k=k))
    K = np.array(obs.gain_matrix(omega))
    # rotation-invariant structure: each 2x2 block is [[x, -y], [y, x]]
    for r in (0, 2):
        assert K[r, 0] == K[r + 1, 1] and K[r, 1] == -K[r + 1, 0]
    A = real_A(omega)
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    lam = np.linalg.eigvals(A)
    lam_obs = np.linalg.eigvals(A - K @ C)
    # exact algebra; 1e-9 relative covers the eigen-solver's rounding on these 4x4 matrices
    assert match_eigs(lam_obs, k * lam) < 1e-9


def test_lo_gain_k1_is_zero_and_discrete_error_poles():
    k_i, k_phi = lo_gains(COEF, 1.0, 157.0)
    assert abs(k_i) == 0.0 and abs(k_phi) == 0.0
    # discrete error map of the implementation: (I - Ts K C) Phi, Phi = d z_k / d z_{k-1}.
    # Its poles must be exp(Ts k lambda) up to the O((Ts k lambda)^2) of the split
    # predict/correct form. Measured pole error relative to |1 - exp(Ts k lambda)| (~ the
    # distance of the pole from 1): 0.5 % (0 rad/s) ... 1.7 % (157 rad/s), consistent with
    # |Ts k lambda| / 2 <= 0.05 -> bound 5 %.
    for omega in (0.0, 50.0, 157.0):
        obs = LuenbergerObserver(MOTOR, TS, LOParams(k=2.0))
        K = np.array(obs.gain_matrix(omega))
        _, M, _ = ekf_model(COEF, TS, [0, 0, 0, 0, omega], 0, 0)
        rep = lambda z: np.array([[z.real, -z.imag], [z.imag, z.real]])
        Phi = np.block([[rep(M[0]), rep(M[1])], [rep(M[2]), rep(M[3])]])
        C = np.hstack([np.eye(2), np.zeros((2, 2))])
        zd = np.linalg.eigvals((np.eye(4) - TS * K @ C) @ Phi)
        zc = np.exp(TS * 2.0 * np.linalg.eigvals(real_A(omega)))
        worst = max(min(abs(z - w) for w in zd) / abs(1 - z) for z in zc)
        assert worst < 0.05, worst
        assert np.all(np.abs(zd) < 1.0)


# --------------------------------------------------------------------------------------------
# discretisation
# --------------------------------------------------------------------------------------------
def test_open_loop_model_tracks_plant():
    """Gains zero, started from the true state: 0.2 s at 311 V / 50 Hz, relative flux error
    < 0.5 % (brief). RK4-equivalent map: ~5e-7 measured. Forward Euler, for contrast, drifts
    by ~12 % (the rotation term p*omega*Ts = 0.063 rad/step adds ~2e-3 amplitude growth per
    step, comparable to the flux decay Ts/Tr = 2.4e-3), which shows the test can fail."""
    X, U, Y = scenario('311V_50Hz')
    n = int(round(0.2 / TS))
    lo = LuenbergerObserver(MOTOR, TS, LOParams(k=1.0, Kp=0.0, Ki=0.0))
    E, _, _ = run(lo, U[:K0 + n + 1], Y[:K0 + n + 1], K0, X[K0, :5])
    Xt = X[K0 + 1:K0 + n + 1]
    assert np.all(E[:, 4] == X[K0, 4])             # speed held: open loop
    _, fe = rel_errors(E, Xt)
    assert fe.max() < 0.005
    assert fe.max() < 1e-5                          # what RK4 actually achieves (margin 20x)
    # the EKF's mean prediction (same map, Cayley-Hamilton closed form)
    x = list(X[K0, :5])
    err = 0.0
    for j in range(n):
        k = K0 + 1 + j
        x, _, _ = ekf_model(COEF, TS, x, U[k, 0], U[k, 1], jacobian=False)
        err = max(err, math.hypot(x[2] - X[k, 2], x[3] - X[k, 3]) / math.hypot(X[k, 2], X[k, 3]))
    assert err < 1e-5
    # forward Euler for contrast
    c = COEF
    i, p = complex(*X[K0, :2]), complex(*X[K0, 2:4])
    beta = complex(c.a5, c.p * X[K0, 4])
    eu = 0.0
    for j in range(n):
        k = K0 + 1 + j
        di = c.a1 * i - c.a3 * beta * p + c.g * complex(*U[k])
        dp = c.a4 * i + beta * p
        i, p = i + TS * di, p + TS * dp
        eu = max(eu, abs(p - complex(*X[k, 2:4])) / abs(complex(*X[k, 2:4])))
    assert eu > 0.05


def test_ekf_jacobian_matches_finite_differences():
    x = [1.3, -0.6, 0.55, 0.62, 140.0]
    xn, M, dz = ekf_model(COEF, TS, x, 250.0, -120.0, 30.0, -40.0)
    rep = lambda z: np.array([[z.real, -z.imag], [z.imag, z.real]])
    F = np.eye(5)
    F[:4, :4] = np.block([[rep(M[0]), rep(M[1])], [rep(M[2]), rep(M[3])]])
    F[:4, 4] = [dz[0].real, dz[0].imag, dz[1].real, dz[1].imag]
    Fd = np.empty((5, 5))
    for j in range(5):
        h = 1e-6 * max(1.0, abs(x[j]))
        xp, xm = list(x), list(x)
        xp[j] += h
        xm[j] -= h
        fp = ekf_model(COEF, TS, xp, 250.0, -120.0, 30.0, -40.0, jacobian=False)[0]
        fm = ekf_model(COEF, TS, xm, 250.0, -120.0, 30.0, -40.0, jacobian=False)[0]
        Fd[:, j] = (np.array(fp) - np.array(fm)) / (2 * h)
    # central differences: truncation ~h^2 * f''' and rounding ~1e-16/h -> ~1e-9 absolute
    assert np.max(np.abs(F - Fd)) < 1e-7
    # and the LO's Horner-form prediction is the same map
    lo = LuenbergerObserver(MOTOR, TS, LOParams(k=1.0, Kp=0.0, Ki=0.0), x0=x)
    lo.step(0.0, 0.0, 250.0, -120.0, 30.0, -40.0)
    assert lo.i_pred == pytest.approx(xn[:2], rel=1e-12, abs=1e-12)


# --------------------------------------------------------------------------------------------
# convergence from a wrong initial state, steady state under load
# --------------------------------------------------------------------------------------------
# Stated convergence times (speed error < 1 % AND flux error < 2 % for good), measured:
# LO (k = 2): 0.11 s at 50 Hz, 0.15 s at 35 Hz -- set by the slow observer pole
#   k * Re(lambda_slow) = 2 * (-18 /s) at 50 Hz, i.e. ln(50)/36 = 0.11 s for the flux;
# EKF: 3-10 ms -- the large P0 (cold start) gives high early gains.
# Load step: transient speed error LO 0.9 % (1.3 rad/s), EKF 1.4 % (2.1 rad/s) at 50 Hz.
CONVERGENCE_BOUND = {'lo': 0.20, 'ekf': 0.05}


@pytest.mark.parametrize('key', list(SCENARIOS))
@pytest.mark.parametrize('name', ['lo', 'ekf'])
@pytest.mark.parametrize('dw', [30.0, -30.0])
def test_convergence_from_wrong_state_and_load_step(key, name, dw):
    X, U, Y = scenario(key)
    obs = make_observer(name, MOTOR, TS, None)
    if name == 'ekf':          # cold start: the configured P0, not the swap covariance
        obs.reset(wrong_start(X, Y, K0, dw), P=np.diag(obs.params.p0))
        E, _, _ = run_from_current(obs, U, Y, K0)
    else:
        E, _, _ = run(obs, U, Y, K0, wrong_start(X, Y, K0, dw))
    Xt = X[K0 + 1:]
    we, fe = rel_errors(E, Xt)
    n_pre = KL - K0 - 1                          # samples before the load step
    t_conv = max(settle_time(we[:n_pre], 0.01), settle_time(fe[:n_pre], 0.02))
    print(f'{name} {key} dw={dw:+.0f}: converged (1 % speed, 2 % flux) in {t_conv * 1e3:.1f} ms')
    assert t_conv < CONVERGENCE_BOUND[name]
    # load step (5 N.m at 1.0 s): the transient error stays small ("rides through") ...
    assert we[n_pre:].max() < 0.03
    # ... and the steady state under load (last 0.3 s) is within 1 % (measured ~1e-5: the
    # model is exact here, so 1 % is the brief's bound, with a wide margin)
    ss = slice(len(we) - int(0.3 / TS), None)
    assert we[ss].max() < 0.01
    assert fe[ss].max() < 0.01


def run_from_current(obs, U, Y, k0):
    """Like run() but without reset (the caller has already set the initial state)."""
    xs = []
    for k in range(k0 + 1, len(Y)):
        obs.step(Y[k, 0], Y[k, 1], U[k, 0], U[k, 1])
        xs.append(obs.x_hat)
    return np.array(xs), None, None


def test_lo_speed_loop_alone_is_fast():
    """With the true flux, a 30 rad/s speed offset is removed by the PI adaptation within tens
    of ms (measured 15 ms to 1 %, 34 ms to 0.1 %, overshoot 0.03 rad/s)."""
    X, U, Y = scenario('311V_50Hz')
    x0 = list(X[K0, :5])
    x0[4] += 30.0
    E, _, _ = run(make_observer('lo', MOTOR, TS, None), U, Y, K0, x0)
    we, _ = rel_errors(E, X[K0 + 1:])
    assert settle_time(we[:KL - K0 - 1], 0.01) < 0.03
    assert settle_time(we[:KL - K0 - 1], 0.001) < 0.07


# --------------------------------------------------------------------------------------------
# EKF consistency (NIS)
# --------------------------------------------------------------------------------------------
def test_ekf_nis_consistent():
    """Seeded white noise sigma = 0.05 A on both currents, R = sigma^2, default Q.

    For a consistent filter nu_k^T S_k^-1 nu_k ~ chi2(2) (mean 2, variance 4), independent
    over k, so N * mean(NIS) ~ chi2(2N). With N = 4000 the 99.9 % band of mean(NIS) is
    [1.90, 2.10] (Wilson-Hilferty, computed below). The plant has NO process noise while Q > 0
    (Q models parameter drift and load steps), so the filter is conservative by design and its
    expected NIS is slightly below 2 (measured ~1.9); the linearisation also correlates the
    innovations slightly. We therefore accept [1.6, 2.4] (+-20 %, i.e. ~9 sigma of the iid
    statistic), which still rejects a mis-scaled R: R = 4 sigma^2 gives ~0.5, R = sigma^2 / 4
    gives ~5 (checked below). Tail check: P(chi2(2) > 5.991) = 5 %; accepted [3 %, 7 %]
    (binomial std for N = 4000 is 0.34 %)."""
    sigma = 0.05
    X, U, Y = simulate(noise=sigma, seed=1234, t_load=math.inf, T=T_START + 0.95)
    burn = int(round(0.1 / TS))
    N = 4000

    def mean_nis(r):
        ekf = make_observer('ekf', MOTOR, TS, {'r': (r, r)})
        _, _, nis = run(ekf, U, Y, K0, X[K0, :5], collect=('x', 'nis'))
        return nis[burn:burn + N]

    nis = mean_nis(sigma ** 2)
    assert len(nis) == N
    z = 3.29                           # two-sided 99.9 %
    nu = 2 * N
    lo_b = nu * (1 - 2 / (9 * nu) - z * math.sqrt(2 / (9 * nu))) ** 3 / N
    hi_b = nu * (1 - 2 / (9 * nu) + z * math.sqrt(2 / (9 * nu))) ** 3 / N
    print(f'mean NIS {nis.mean():.3f} (iid 99.9 % band [{lo_b:.3f}, {hi_b:.3f}]), '
          f'tail {np.mean(nis > 5.991) * 100:.2f} %')
    assert 1.6 <= nis.mean() <= 2.4
    assert 0.03 <= np.mean(nis > 5.991) <= 0.07
    assert mean_nis(4 * sigma ** 2).mean() < 1.6          # R too large -> rejected
    assert mean_nis(sigma ** 2 / 4).mean() > 2.4          # R too small -> rejected
    # S exposed, 2x2 symmetric positive definite
    ekf = make_observer('ekf', MOTOR, TS, {'r': (sigma ** 2, sigma ** 2)})
    run(ekf, U[:K0 + 100], Y[:K0 + 100], K0, X[K0, :5])
    (s11, s12), (s21, s22) = ekf.S
    assert s12 == s21 and s11 > sigma ** 2 and s22 > sigma ** 2 and s11 * s22 > s12 * s12


# --------------------------------------------------------------------------------------------
# bumpless reset / observer swap
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize('src, dst', [('lo', 'ekf'), ('ekf', 'lo'), ('lo', 'lo'), ('ekf', 'ekf')])
def test_reset_is_bumpless(src, dst):
    """Run `src` from the true state; at 0.3 s (steady) a FRESH `dst` is reset to src.x_hat and
    continues. x_hat equals the given state exactly, and the following estimates are
    continuous: the step-to-step change of omega right after the swap is no larger than the
    running observers' own step-to-step changes (+0.05 rad/s) and the flux does not move more
    than 0.1 % per step."""
    sigma = 0.01
    X, U, Y = simulate(noise=sigma, seed=77, t_load=math.inf, T=T_START + 0.5)
    a = make_observer(src, MOTOR, TS, None)
    a.reset(X[K0, :5])
    ks = K0 + int(0.3 / TS)
    w_a = []
    for k in range(K0 + 1, ks + 1):
        a.step(Y[k, 0], Y[k, 1], U[k, 0], U[k, 1])
        w_a.append(a.x_hat[4])
    given = list(a.x_hat)
    b = make_observer(dst, MOTOR, TS, None)
    b.reset(given)
    assert b.x_hat == given
    w_b = [given[4]]
    flux = [b.flux_hat]
    for k in range(ks + 1, ks + 200):
        b.step(Y[k, 0], Y[k, 1], U[k, 0], U[k, 1])
        w_b.append(b.x_hat[4])
        flux.append(b.flux_hat)
    jump_b = np.abs(np.diff(w_b[:20])).max()
    # reference: step-to-step variation of a running observer of type dst
    ref = make_observer(dst, MOTOR, TS, None)
    ref.reset(X[K0, :5])
    w_r = []
    for k in range(K0 + 1, ks + 200):
        ref.step(Y[k, 0], Y[k, 1], U[k, 0], U[k, 1])
        w_r.append(ref.x_hat[4])
    run_var = np.abs(np.diff(w_r[-400:])).max()
    assert jump_b <= run_var + 0.05, (jump_b, run_var)
    assert np.abs(np.diff(flux)).max() / flux[0] < 1e-3
    assert abs(w_b[-1] - X[ks + 198, 4]) / X[ks + 198, 4] < 0.01


def test_lo_reset_sets_integrator():
    lo = make_observer('lo', MOTOR, TS, None)
    lo.reset([1.0, 2.0, 0.5, -0.5, 123.0])
    assert lo.integral_state == 123.0 and lo.x_hat[4] == 123.0


# --------------------------------------------------------------------------------------------
# known disturbance input d (FTC fault estimate, paper eq. 1 / 43)
# --------------------------------------------------------------------------------------------
def test_disturbance_input():
    """Plant with a constant eq. 1 fault f_s = (50, -30) A/s (a DC current component of ~2 A
    through Rs; = a 3.3 V voltage error), noise sigma = 0.01 A. Given d = f_s the observer model
    matches the plant: the innovation is at the noise level (rms < 1.3 sigma: the one-step
    prediction adds the observer's own estimation error, measured LO 1.06 sigma, EKF 1.17
    sigma; mean < 0.2 sigma, vs. the standard error sigma/sqrt(N) = 2e-4 A). Without d the
    innovation carries the fault: |mean| > sigma (measured LO ~0.8 A, EKF ~0.03 A -- the EKF absorbs
    most of it in biased flux/speed, which is why the FTC needs eq. 42, not just the residual).

    The plant's inertia is 100x nominal (EV: vehicle inertia referred to the shaft; the
    observers do not use J): with the nominal J the DC current's 50 Hz torque ripple makes a
    ~2.6 rad/s speed ripple that the observers' speed models (constant speed per step) cannot
    follow, which would mask the d path under test."""
    sigma = 0.01
    fs = (50.0, -30.0)
    X0, _, _ = scenario('311V_50Hz')
    x0 = list(X0[K0])
    theta0 = 2 * math.pi * 50.0 * TS * (K0 + 1)           # continue the supply phase
    heavy = MotorParams(J=100 * MOTOR.J)
    X, U, Y = simulate(T=0.6, t_load=math.inf, fs=fs, noise=sigma, seed=5, motor=heavy,
                       x0=x0, theta0=theta0)
    ev = slice(int(0.3 / TS), None)       # after the DC transient
    for name in ('lo', 'ekf'):
        cfg = {'r': (sigma ** 2, sigma ** 2)} if name == 'ekf' else None
        res = {}
        for with_d in (True, False):
            obs = make_observer(name, MOTOR, TS, cfg)
            d = fs if with_d else (0.0, 0.0)
            _, nu, _ = run(obs, U, Y, 0, X[0, :5], d=d, collect=('x', 'nu'))
            res[with_d] = nu[ev]
        rms = np.sqrt(np.mean(res[True] ** 2, axis=0))
        print(f'{name}: innovation rms with d {rms / sigma} sigma, mean without d '
              f'{res[False].mean(axis=0)} A')
        assert np.all(rms < 1.3 * sigma)
        assert np.all(np.abs(res[True].mean(axis=0)) < 0.2 * sigma)
        assert np.linalg.norm(res[False].mean(axis=0)) > sigma


# --------------------------------------------------------------------------------------------
# determinism and speed
# --------------------------------------------------------------------------------------------
def test_deterministic_bitwise():
    X, U, Y = simulate(noise=0.02, seed=9, t_load=math.inf, T=T_START + 0.05)
    for name in ('lo', 'ekf'):
        runs = [run(make_observer(name, MOTOR, TS, None), U, Y, K0, X[K0, :5])[0]
                for _ in range(2)]
        assert np.array_equal(runs[0], runs[1])


def _lo_speed_noise(Ts, sigma, tau_p, seed=3):
    """Std of the LO speed estimate at steady state, 200 V / 35 Hz supply, noisy currents."""
    import numpy as np
    from imftc_observers.luenberger import LOParams, LuenbergerObserver
    from imftc_common.motor_params import MotorParams
    from imftc_plant.motor import InductionMotor
    m = MotorParams()
    plant = InductionMotor(m, n_sub=2)
    w = 2 * math.pi * 35.0
    n_settle, n_meas = int(1.5 / Ts), int(0.5 / Ts)
    u = (0.0, 0.0)
    for k in range(n_settle):
        u = (200.0 * math.cos(w * k * Ts), 200.0 * math.sin(w * k * Ts))
        plant.step(u[0], u[1], 0.0, Ts)
    obs = LuenbergerObserver(m, Ts, LOParams(tau_p=tau_p))
    obs.reset(plant.x[:5])
    rng = np.random.default_rng(seed)
    err = []
    for k in range(n_settle, n_settle + n_meas):
        obs.step(plant.x[0] + sigma * rng.standard_normal(),
                 plant.x[1] + sigma * rng.standard_normal(), u[0], u[1])
        err.append(obs.x_hat[4] - plant.x[4])
        u = (200.0 * math.cos(w * k * Ts), 200.0 * math.sin(w * k * Ts))
        plant.step(u[0], u[1], 0.0, Ts)
    return float(np.std(err))


def test_lo_proportional_filter_makes_speed_noise_follow_the_noise_density():
    # Same noise density (sigma^2 Ts) at Ts and Ts/2. The noise-driven part of the speed error,
    # sqrt(var(noisy) - var(noiseless)) (errors add for small noise), grows by ~sqrt(2) without
    # the filter because the proportional path passes the per-sample noise (measured 1.30;
    # > 1.2 asserted); with tau_p = 1 ms >> Ts it sees the fixed noise bandwidth 1/(2 tau_p):
    # within 10 % (measured 0.99; a 0.5 s std estimate has a few % statistical error).
    s = 0.05

    def noise_part(tau):
        out = []
        for Ts, sigma in ((2e-4, s), (1e-4, s * math.sqrt(2))):
            noisy, clean = _lo_speed_noise(Ts, sigma, tau), _lo_speed_noise(Ts, 0.0, tau)
            out.append(math.sqrt(noisy ** 2 - clean ** 2))
        return out
    raw, filt = noise_part(0.0), noise_part(1e-3)
    assert raw[1] / raw[0] > 1.2
    assert abs(filt[1] / filt[0] - 1.0) < 0.10
    assert filt[0] < raw[0]


# --------------------------------------------------------------------------------------------
# resistance-factor adaptation (issue 8; base.resistance_step, Kubota et al. 1993)
# --------------------------------------------------------------------------------------------
def _track_kappa(obs, X, U, Y):
    """Run ``obs`` from the true state at K0; return its kappa per step and the final
    relative flux error."""
    obs.reset(X[K0, :5])
    ks = []
    for k in range(K0 + 1, len(Y)):
        obs.step(Y[k, 0], Y[k, 1], U[k, 0], U[k, 1])
        ks.append(obs.r_factor)
    x = obs.x_hat
    return ks, math.hypot(x[2] - X[-1, 2], x[3] - X[-1, 3]) / math.hypot(*X[-1, 2:4])


@pytest.mark.parametrize('name', ['lo', 'ekf'])
def test_resistance_adaptation_moves_to_the_plant_factor(name):
    """Plant Rs, Rr = 1.6 x nominal, open loop at low frequency (60 V / 8 Hz, 2 N.m motoring
    load, where the Rs drop is a large part of the voltage), the observer started from the
    true state at 0.6 s with kappa = 1 (nominal). Measured: with gamma_r = 15 (paper.yaml)
    kappa reaches 1.35 (LO) / 1.23 (EKF) in 2 s, with 50 1.57 / 1.50: the observer absorbs
    part of the current error in its flux and speed, so the effective rate is a fraction of
    gamma_r (a resistance is thermal; seconds are fast enough). Checked: kappa rises
    monotonically (sampled every 0.4 s) without overshooting 1.6, ends above 1.2 (gamma 15)
    and within 8 % of 1.6 (gamma 50), and the final flux error is below 0.6 x (gamma 15) and
    0.25 x (gamma 50) that of the non-adaptive observer."""
    hot = MotorParams(Rs=1.6 * MOTOR.Rs, Rr=1.6 * MOTOR.Rr)
    X, U, Y = simulate(V=60.0, f=8.0, T=2.6, t_load=0.0, T_L=2.0, motor=hot)
    ferr = {}
    for gamma in (0.0, 15.0, 50.0):
        obs = make_observer(name, MOTOR, TS, {'gamma_r': gamma})
        ks, ferr[gamma] = _track_kappa(obs, X, U, Y)
        if gamma:
            samples = ks[::2000] + [ks[-1]]
            assert all(b >= a for a, b in zip(samples, samples[1:])), samples
            assert max(ks) <= 1.6 * 1.01
        if gamma == 15.0:
            assert ks[-1] > 1.2
        if gamma == 50.0:
            assert ks[-1] == pytest.approx(1.6, rel=0.08)
    assert ferr[15.0] < 0.6 * ferr[0.0]
    assert ferr[50.0] < 0.25 * ferr[0.0]


@pytest.mark.parametrize('factor', [1.6, 0.7])
def test_joint_resistance_state_converges_to_the_plant_factor(factor):
    """EKF with kappa as a sixth state (q_r = 1e-9, paper.yaml), same open-loop case as above
    (60 V / 8 Hz, 2 N.m motoring, sensor noise 0.02 A), reset to the true state at 0.6 s with
    kappa = 1 and the reset variance p_reset_r = 0.09. Measured (x1.6 / x0.7): kappa 1.588 /
    0.700 at 0.1 s, 1.598 / 0.706 at the end; flux error at the end 0.06 % / 0.09 % against
    2.6 % / 1.4 % for the non-adaptive filter. Checked with margins for another noise draw:
    kappa within 3 % of the plant's from 0.2 s to the end, final flux error < 0.2 x that of the
    non-adaptive EKF, speed error at the end < 1 rad/s."""
    hot = MotorParams(Rs=factor * MOTOR.Rs, Rr=factor * MOTOR.Rr)
    X, U, Y = simulate(V=60.0, f=8.0, T=2.6, t_load=0.0, T_L=2.0, motor=hot, noise=0.02)
    ferr = {}
    for q_r in (0.0, 1e-9):
        obs = make_observer('ekf', MOTOR, TS, {'q_r': q_r})
        ks, ferr[q_r] = _track_kappa(obs, X, U, Y)
        if q_r:
            late = np.array(ks[int(0.2 / TS):])
            assert np.abs(late / factor - 1.0).max() < 0.03
            assert abs(obs.x_hat[4] - X[-1, 4]) < 1.0
        else:
            assert ks[-1] == 1.0
    assert ferr[1e-9] < 0.2 * ferr[0.0]


def test_joint_resistance_validation_and_interface():
    """q_r and the dual law exclude each other; bad values name their key; the public state
    stays 5 long, P is 6x6 and reset accepts a 5x5 or 6x6 P."""
    for cfg, key in (({'q_r': -1.0}, 'q_r'), ({'p0_r': 0.0}, 'p0_r'),
                     ({'p_reset_r': -1.0}, 'p_reset_r'), ({'r_hold_regen': 1}, 'r_hold_regen'),
                     ({'q_r': 1e-9, 'gamma_r': 15.0}, 'q_r')):
        with pytest.raises(ValueError, match=f'observer.ekf.{key}'):
            make_observer('ekf', MOTOR, TS, cfg)
    ekf = make_observer('ekf', MOTOR, TS, {'q_r': 1e-9})
    assert ekf.P.shape == (6, 6) and ekf.r_factor == 1.0
    ekf.step(0.1, 0.0, 10.0, 0.0)
    assert len(ekf.x_hat) == 5
    ekf.reset([0.0] * 5, P=np.eye(5))
    assert ekf.P.shape == (6, 6) and ekf.P[5, 5] == ekf.params.p_reset_r
    with pytest.raises(ValueError, match='6x6'):
        ekf.reset([0.0] * 5, P=np.eye(4))


def test_resistance_adaptation_off_is_the_paper_observer():
    """gamma_r = 0 (default): bitwise the same estimates as before the option existed
    (kappa stays exactly 1, no coefficient is touched)."""
    X, U, Y = simulate(T=0.8, noise=0.02)
    a, _, _ = run(make_observer('lo', MOTOR, TS), U, Y, K0, X[K0, :5])
    b, _, _ = run(make_observer('lo', MOTOR, TS, {'gamma_r': 0.0}), U, Y, K0, X[K0, :5])
    assert np.array_equal(a, b)


def test_resistance_and_phi_min_validation():
    for cfg, key in (({'gamma_r': -1.0}, 'gamma_r'), ({'r_factor_min': 0.0}, 'r_factor_min'),
                     ({'r_factor_max': 0.9}, 'r_factor_max')):
        for name in ('lo', 'ekf'):
            with pytest.raises(ValueError, match=key):
                make_observer(name, MOTOR, TS, cfg)
    with pytest.raises(ValueError, match='phi_min'):
        make_observer('ekf', MOTOR, TS, {'phi_min': -0.1})
