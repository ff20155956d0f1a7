"""Compiled step of the adaptive Luenberger observer (paper eq. 31-34, corrected).

Not in the paper (implementation). ``LuenbergerObserver.step`` calls :func:`lo_step`, so the
observer node and the monolithic simulator run one code path. The expressions and their order
are those of the Python step it replaces (Horner form of the RK4-equivalent map, luenberger.py);
numba without fastmath reproduces Python's float and complex arithmetic bit for bit (a real
operand promoted to complex(x, 0.0), CPython 3.11), so the bags are unchanged.

Signature given: compiled (or loaded from numba's on-disk cache) at import.
"""
from __future__ import annotations

from imftc_common.jit import njit

# c[] indices (constants; A1, A4, A5, KI_RE, KPHI_C scale with the resistance factor)
(C_A1, C_A3, C_A4, C_A5, C_G, C_P, C_H, C_H2, C_H3, C_H4, C_KI_RE, C_KI_IM, C_KPHI_C,
 C_INV_A3, C_KP, C_KITS, C_LP, C_WMAX) = range(18)
CONST_LEN = 18
# s[] indices (state): i, phi (re, im), omega_hat, PI integral, filtered eps
S_IR, S_II, S_PR, S_PI, S_W, S_INT, S_EPSF = range(7)
STATE_LEN = 7
# out[] indices: a-priori i and phi, innovation, eps
O_IPR, O_IPI, O_PPR, O_PPI, O_ER, O_EI, O_EPS = range(7)
OUT_LEN = 7


@njit('void(f8[::1], f8[::1], f8, f8, f8, f8, f8, f8, f8[::1])', cache=True)
def lo_step(s, c, y_alpha, y_beta, u_alpha, u_beta, d_alpha, d_beta, out):
    """One LO step in place on the state s (LuenbergerObserver.step: predict, correct, adapt)."""
    a1 = c[C_A1]
    a3 = c[C_A3]
    a4 = c[C_A4]
    we = c[C_P] * s[S_W]
    beta = complex(c[C_A5], we)
    a3b = a3 * beta
    i0 = complex(s[S_IR], s[S_II])
    p0 = complex(s[S_PR], s[S_PI])
    g = c[C_G]
    fi = a1 * i0 - a3b * p0 + complex(g * u_alpha + d_alpha, g * u_beta + d_beta)
    fp = a4 * i0 + beta * p0
    h4 = c[C_H4]
    wi = fi + h4 * (a1 * fi - a3b * fp)
    wp = fp + h4 * (a4 * fi + beta * fp)
    h3 = c[C_H3]
    vi = fi + h3 * (a1 * wi - a3b * wp)
    vp = fp + h3 * (a4 * wi + beta * wp)
    h2 = c[C_H2]
    wi = fi + h2 * (a1 * vi - a3b * vp)
    wp = fp + h2 * (a4 * vi + beta * vp)
    h = c[C_H]
    ip = i0 + h * wi
    pp = p0 + h * wp
    e = complex(y_alpha, y_beta) - ip
    tki = complex(c[C_KI_RE], c[C_KI_IM] * we)
    i1 = ip + tki * e
    p1 = pp + (c[C_KPHI_C] - tki * c[C_INV_A3]) * e
    er = e.real
    ei = e.imag
    eps = er * pp.imag - ei * pp.real
    wmax = c[C_WMAX]
    I = s[S_INT] + c[C_KITS] * eps
    if I > wmax:
        I = wmax
    elif I < -wmax:
        I = -wmax
    e_p = eps
    lp = c[C_LP]
    if lp != 1.0:
        e_p = s[S_EPSF] + lp * (eps - s[S_EPSF])
        s[S_EPSF] = e_p
    w = c[C_KP] * e_p + I
    if w > wmax:
        w = wmax
    elif w < -wmax:
        w = -wmax
    s[S_IR] = i1.real
    s[S_II] = i1.imag
    s[S_PR] = p1.real
    s[S_PI] = p1.imag
    s[S_W] = w
    s[S_INT] = I
    out[O_IPR] = ip.real
    out[O_IPI] = ip.imag
    out[O_PPR] = pp.real
    out[O_PPI] = pp.imag
    out[O_ER] = er
    out[O_EI] = ei
    out[O_EPS] = eps
