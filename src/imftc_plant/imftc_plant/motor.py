"""Induction-motor model in the stationary alpha-beta frame (paper section 2.1, eq. 1-5).

Conventions (see docs/model.md):

* Amplitude-invariant Clarke transform, so the electromagnetic torque carries the factor 3/2:
  ``T_e = (3/2) p (Lm/Lr) (phi_r_alpha i_s_beta - phi_r_beta i_s_alpha)``.
* ``omega`` is the mechanical rotor speed (rad/s). The paper writes the electrical equations
  with a single ``omega``; physically the flux rotates with the electrical speed ``p*omega``,
  so ``p*omega`` appears in F (eq. 2) here.
* The paper omits the mechanical equation's friction and the pole-pair number; we use
  ``J domega/dt = T_e - T_L - f_v omega`` with p = 2 and a small viscous f_v (both configurable).
* f_s (eq. 1, "actuator fault") enters the two current derivatives with gamma = [I2; 0].

State vector ``x = [i_s_alpha, i_s_beta, phi_r_alpha, phi_r_beta, omega, theta]`` (theta is the
mechanical rotor angle, kept for completeness and wrapped to [0, 2*pi)).
"""
from __future__ import annotations

import math

from imftc_common.motor_params import MotorCoeffs, MotorParams

import numpy as np

from . import motor_kernel

N_STATE = 6
STATE_NAMES = ('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega', 'theta')
TWO_PI = 2.0 * math.pi


def torque_e(c: MotorCoeffs, i_sa: float, i_sb: float, phi_ra: float, phi_rb: float) -> float:
    """Electromagnetic torque, amplitude-invariant Clarke (3/2 factor); paper eq. 22 numerator."""
    return c.k_T * (phi_ra * i_sb - phi_rb * i_sa)


def derivatives(c: MotorCoeffs, i_sa, i_sb, phi_ra, phi_rb, omega,
                u_a, u_b, T_L, f_s1=0.0, f_s2=0.0):
    """Right-hand side of paper eq. 1-2 plus the mechanical equation.

    Returns (di_sa, di_sb, dphi_ra, dphi_rb, domega). theta' = omega is added by the caller.
    """
    w_e = c.p * omega
    di_sa = c.a1 * i_sa + c.a2 * phi_ra + c.a3 * w_e * phi_rb + c.g * u_a + f_s1
    di_sb = c.a1 * i_sb - c.a3 * w_e * phi_ra + c.a2 * phi_rb + c.g * u_b + f_s2
    dphi_ra = c.a4 * i_sa + c.a5 * phi_ra - w_e * phi_rb
    dphi_rb = c.a4 * i_sb + w_e * phi_ra + c.a5 * phi_rb
    T_e = c.k_T * (phi_ra * i_sb - phi_rb * i_sa)
    domega = (T_e - T_L - c.f_v * omega) / c.J
    return di_sa, di_sb, dphi_ra, dphi_rb, domega


def rk4_step(c: MotorCoeffs, x, u_a, u_b, T_L, h, f_s1=0.0, f_s2=0.0):
    """One classical RK4 step of length h with inputs held (zero-order hold). Returns a list."""
    i1, i2, p1, p2, w, th = x
    k1 = derivatives(c, i1, i2, p1, p2, w, u_a, u_b, T_L, f_s1, f_s2)
    hh = 0.5 * h
    k2 = derivatives(c, i1 + hh * k1[0], i2 + hh * k1[1], p1 + hh * k1[2], p2 + hh * k1[3],
                     w + hh * k1[4], u_a, u_b, T_L, f_s1, f_s2)
    k3 = derivatives(c, i1 + hh * k2[0], i2 + hh * k2[1], p1 + hh * k2[2], p2 + hh * k2[3],
                     w + hh * k2[4], u_a, u_b, T_L, f_s1, f_s2)
    k4 = derivatives(c, i1 + h * k3[0], i2 + h * k3[1], p1 + h * k3[2], p2 + h * k3[3],
                     w + h * k3[4], u_a, u_b, T_L, f_s1, f_s2)
    s = h / 6.0
    out = [x[j] + s * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]) for j in range(5)]
    # theta' = omega, integrated with the same RK4 weights on the omega stages
    w2 = w + hh * k1[4]
    w3 = w + hh * k2[4]
    w4 = w + h * k3[4]
    out.append((th + s * (w + 2.0 * w2 + 2.0 * w3 + w4)) % TWO_PI)
    return out


def check_model(params: MotorParams, n_sub) -> None:
    """Raise ValueError naming the key: the motor parameters and the RK4 sub-step count."""
    params.validate()
    if not (isinstance(n_sub, int) and n_sub >= 1):
        raise ValueError(f'plant.n_sub: must be an integer >= 1, got {n_sub!r}')


class InductionMotor:
    """Stateful plant: integrates eq. 1-2 + mechanics over one sample period with RK4 sub-steps.

    Voltage, load torque, the dynamics fault f_s and the resistance factors are held constant
    over the period (zero-order hold, as an inverter and a digital controller do).
    """

    def __init__(self, params: MotorParams, n_sub: int = 2, x0=None):
        check_model(params, n_sub)
        self.params = params
        self.n_sub = n_sub
        self.x = [0.0] * N_STATE if x0 is None else [float(v) for v in x0]
        self._xa = np.array(self.x, dtype=float)     # the kernel's state (x is its list copy)
        self._x_seen = self.x
        self._kb = np.empty(motor_kernel.SCRATCH_LEN)
        self._factors = (1.0, 1.0)
        self.coeffs = params.coefficients()
        self._cv = motor_kernel.coeff_vector(self.coeffs)

    def set_resistance_factors(self, Rs_factor: float, Rr_factor: float) -> None:
        """Time-varying Rs, Rr (paper section 6: +50 % between 14 s and 16 s)."""
        if (Rs_factor, Rr_factor) != self._factors:
            self._factors = (Rs_factor, Rr_factor)
            self.coeffs = self.params.coefficients(Rs_factor, Rr_factor)
            self._cv = motor_kernel.coeff_vector(self.coeffs)

    def step(self, u_a: float, u_b: float, T_L: float, Ts: float,
             f_s1: float = 0.0, f_s2: float = 0.0) -> list:
        """Advance the state by Ts; returns the new state list (also kept in self.x).

        n_sub rk4_step calls, compiled (:func:`.motor_kernel.rk4_steps`, bitwise equal)."""
        xa = self._xa
        if self.x is not self._x_seen:      # x replaced from outside since the last step
            xa[:] = self.x
        motor_kernel.rk4_steps(xa, self._cv, u_a, u_b, T_L, Ts / self.n_sub, self.n_sub,
                               f_s1, f_s2, self._kb)
        x = xa.tolist()
        self.x = self._x_seen = x
        return x

    def torque_e(self) -> float:
        """Electromagnetic torque of the current state (N.m)."""
        x = self.x
        return torque_e(self.coeffs, x[0], x[1], x[2], x[3])


def clarke(i_a: float, i_b: float, i_c: float):
    """Amplitude-invariant Clarke transform (a, b, c) -> (alpha, beta)."""
    return ((2.0 / 3.0) * (i_a - 0.5 * i_b - 0.5 * i_c), (i_b - i_c) / math.sqrt(3.0))


def inverse_clarke(i_alpha: float, i_beta: float):
    """Inverse amplitude-invariant Clarke (alpha, beta) -> (a, b, c) for a zero-sequence-free set."""
    h = 0.5 * math.sqrt(3.0) * i_beta
    return i_alpha, -0.5 * i_alpha + h, -0.5 * i_alpha - h
