"""The compiled LO step (imftc_observers.lo_kernel) is bitwise the Python step it replaced.

The reference below is the LuenbergerObserver.step arithmetic as it was written in Python
(paper eq. 31-34, Horner form of the RK4-equivalent map); numba without fastmath must give the
same bits, since every LO bag depends on it.
"""
from __future__ import annotations

import math

import numpy as np

from imftc_observers.luenberger import LOParams, LuenbergerObserver
from imftc_common.motor_params import MotorParams

MOTOR = MotorParams()
TS = 200e-6


def _python_step(o, st, y_a, y_b, u_a, u_b, d_a, d_b, kappa):
    """One step of the pre-kernel Python code; st = [i, phi, w, I, eps_f] (complex i, phi)."""
    c = o.coeffs
    p = o.params
    a1, a4, a5 = c.a1 * kappa, c.a4 * kappa, c.a5 * kappa
    one_k = 1.0 - p.k
    ki_re = one_k * (c.a1 + c.a5) * TS * kappa
    ki_im = one_k * TS
    kphi_c = ((1.0 - p.k * p.k) * (c.a1 + c.a3 * c.a4)) / c.a3 * TS * kappa
    a3 = c.a3
    i0, p0, w0, I0, eps_f = st
    we = float(c.p) * w0
    beta = complex(a5, we)
    a3b = a3 * beta
    fi = a1 * i0 - a3b * p0 + complex(c.g * u_a + d_a, c.g * u_b + d_b)
    fp = a4 * i0 + beta * p0
    wi = fi + TS / 4.0 * (a1 * fi - a3b * fp)
    wp = fp + TS / 4.0 * (a4 * fi + beta * fp)
    vi = fi + TS / 3.0 * (a1 * wi - a3b * wp)
    vp = fp + TS / 3.0 * (a4 * wi + beta * wp)
    wi = fi + TS / 2.0 * (a1 * vi - a3b * vp)
    wp = fp + TS / 2.0 * (a4 * vi + beta * vp)
    ip = i0 + TS * wi
    pp = p0 + TS * wp
    e = complex(y_a, y_b) - ip
    tki = complex(ki_re, ki_im * we)
    i1 = ip + tki * e
    p1 = pp + (kphi_c - tki * (1.0 / a3)) * e
    eps = e.real * pp.imag - e.imag * pp.real
    wmax = float(p.omega_max)
    I = min(wmax, max(-wmax, I0 + float(p.Ki) * TS * eps))
    lp = 1.0 - math.exp(-TS / p.tau_p) if p.tau_p > 0 else 1.0
    e_p = eps
    if lp != 1.0:
        e_p = eps_f = eps_f + lp * (eps - eps_f)
    w = min(wmax, max(-wmax, float(p.Kp) * e_p + I))
    return [i1, p1, w, I, eps_f], (ip.real, ip.imag), (e.real, e.imag)


def test_lo_step_bitwise_equals_python():
    rng = np.random.default_rng(3)
    o = LuenbergerObserver(MOTOR, TS, LOParams(tau_p=1e-3))
    x0 = [0.5, -0.2, 0.6, 0.3, 80.0]
    o.reset(x0)
    st = [complex(x0[0], x0[1]), complex(x0[2], x0[3]), x0[4], x0[4], 0.0]
    for k in range(2000):
        y = rng.normal(0, 3, 2)
        u = rng.normal(0, 250, 2)
        d = rng.normal(0, 30, 2)
        st, ip, e = _python_step(o, st, y[0], y[1], u[0], u[1], d[0], d[1], o.r_factor)
        o.step(y[0], y[1], u[0], u[1], d[0], d[1])
        assert o.x_hat == [st[0].real, st[0].imag, st[1].real, st[1].imag, st[2]], k
        assert o.i_pred == ip and o.innovation == e
        assert o.integral_state == st[3]
