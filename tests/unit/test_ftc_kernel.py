"""The compiled exosystem-estimator steps (imftc_control.ftc_kernel) against numpy
transcriptions of their equations (paper eq. 8-11 with the steady-state gain).

Tolerance: numpy's products go through OpenBLAS (blocked, fused multiply-add), the kernels sum
in ascending order; over 2000 steps of a 5-state estimator the two stay within 1e-12 of the
signal scale (a few ulp per step, not accumulated: the estimator is stable, |eig| < 1).
"""
from __future__ import annotations

import math

import numpy as np

from imftc_control.ftc import FTCParams, HarmonicFaultEstimator, PhasorFaultEstimator

TS = 200e-6


def _signal(k):
    t = k * TS
    return (0.4 * math.sin(2 * math.pi * 15 * t) + 0.1 + 0.01 * math.cos(k),
            0.3 * math.cos(2 * math.pi * 35 * t) - 0.05)


def test_harmonic_step_equals_numpy():
    e = HarmonicFaultEstimator(FTCParams(frequencies_hz=(15.0, 35.0), include_dc=True,
                                         q=1e-4, r=1.0), TS)
    psi = np.zeros_like(e.psi)
    worst = peak = 0.0
    for k in range(2000):
        za, zb = _signal(k)
        z = np.array([za, zb])
        prior = psi @ e.Theta
        post = prior + (z - prior) * float(e.Theta @ e.L)
        psi = psi @ e._M.T + np.outer(z, e._PL)
        nxt = psi @ e.Theta
        got = e.step(za, zb)
        peak = max(peak, abs(got[0]))
        worst = max(worst, np.abs(np.array(got) - np.r_[post, nxt]).max(),
                    np.abs(e.psi - psi).max())
    assert peak > 0.05                # started at 0, it has picked the signal up
    assert worst <= 1e-12


def test_phasor_step_equals_numpy():
    p = FTCParams(frequencies_hz=(15.0,), include_dc=True, q=1e-4, r=1.0, phasor=True)
    e = PhasorFaultEstimator(p, TS)
    psi = np.zeros_like(e.psi)
    worst = peak = 0.0
    for k in range(2000):
        za, zb = _signal(k)
        z = np.array([za, zb])
        post_state = psi + e.L @ (z - e.H @ psi)
        post = e.H @ post_state
        psi = e.Phi @ post_state
        nxt = e.H @ psi
        got = e.step(za, zb)
        peak = max(peak, abs(got[0]))
        worst = max(worst, np.abs(np.array(got) - np.r_[post, nxt]).max(),
                    np.abs(e.psi - psi).max())
    assert peak > 0.05
    assert worst <= 1e-12
