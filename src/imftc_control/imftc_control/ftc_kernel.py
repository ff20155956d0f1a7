"""Compiled steps of the FTC's exosystem estimators (paper eq. 8-11, steady-state gain).

Not in the paper (implementation). ``HarmonicFaultEstimator.step`` and
``PhasorFaultEstimator.step`` call these, so the controller node and the monolithic simulator
run one code path. numba without fastmath; the matrix-vector products are loops summing over
the inner index in ascending order. The numpy code before handed them to OpenBLAS (gemv/gemm,
blocked order with fused multiply-adds on this machine), so the estimates differ from it in
the last bits (tests/unit/test_ftc_kernel.py: <= 1e-13 relative to a numpy transcription).

Signatures are given: compiled (or loaded from numba's on-disk cache) at import.
"""
from __future__ import annotations

import numpy as np
from imftc_common.jit import njit


@njit('void(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8, f8, f8, f8[::1])', cache=True)
def harmonic_step(psi, M, PL, Theta, thl, z_alpha, z_beta, out):
    """HarmonicFaultEstimator.step in place on psi (2 x n, a-priori per channel):
    out = (f_k|k alpha, beta, f_k+1|k alpha, beta); thl = Theta L, M = Phi (I - L Theta),
    PL = Phi L."""
    n = psi.shape[1]
    tmp = np.empty(n)
    for ch in range(2):
        z = z_alpha if ch == 0 else z_beta
        prior = 0.0
        for k in range(n):
            prior += psi[ch, k] * Theta[k]
        out[ch] = prior + (z - prior) * thl
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += psi[ch, k] * M[i, k]
            tmp[i] = s + z * PL[i]
        nxt = 0.0
        for i in range(n):
            psi[ch, i] = tmp[i]
            nxt += tmp[i] * Theta[i]
        out[2 + ch] = nxt


@njit('void(f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8, f8, f8[::1])', cache=True)
def phasor_step(psi, L, Phi, H, z_alpha, z_beta, out):
    """PhasorFaultEstimator.step in place on psi (n, a-priori): out as harmonic_step."""
    n = psi.shape[0]
    h0 = 0.0
    h1 = 0.0
    for k in range(n):
        h0 += H[0, k] * psi[k]
        h1 += H[1, k] * psi[k]
    e0 = z_alpha - h0
    e1 = z_beta - h1
    post = np.empty(n)
    for i in range(n):
        post[i] = psi[i] + (L[i, 0] * e0 + L[i, 1] * e1)
    for r in range(2):
        s = 0.0
        for k in range(n):
            s += H[r, k] * post[k]
        out[r] = s
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += Phi[i, k] * post[k]
        psi[i] = s
    for r in range(2):
        s = 0.0
        for k in range(n):
            s += H[r, k] * psi[k]
        out[2 + r] = s
