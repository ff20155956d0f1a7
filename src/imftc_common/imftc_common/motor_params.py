"""Induction-motor parameters (paper Table 2) and the eq. 5 coefficients derived from them.

Shared by the plant (the TRUE machine), the observers and the controller (the NOMINAL machine
they are designed on): they live here, in the bottom layer, so that no middle package needs
another one for them (docs/architecture.md, layers).
"""
from __future__ import annotations

from dataclasses import dataclass

from imftc_common.checks import finite_number, is_finite_number, positive


@dataclass(frozen=True)
class MotorParams:
    """Machine parameters. Defaults: paper Table 2 (1 kW, 5 N.m); p and f_v are our choice.

    f_v = 1e-4 N.m.s/rad keeps the no-load DOL slip below 0.02 % (docs/model.md).
    """

    Rs: float = 1.275
    Rr: float = 5.1498
    Ls: float = 0.4991
    Lr: float = 0.4331
    Lm: float = 0.4331
    J: float = 0.0035
    p: int = 2
    f_v: float = 1.0e-4

    def validate(self, prefix: str = 'motor') -> None:
        """Raise ValueError('<key>: reason') for physically impossible values."""
        for key in ('Rs', 'Rr', 'Ls', 'Lr', 'Lm', 'J'):
            finite_number(getattr(self, key), f'{prefix}.{key}', '> 0', positive)
        if not (isinstance(self.p, int) and self.p >= 1):
            raise ValueError(f'{prefix}.p: pole pairs must be an integer >= 1, got {self.p!r}')
        if not (is_finite_number(self.f_v) and self.f_v >= 0):
            raise ValueError(f'{prefix}.f_v: must be finite and >= 0, got {self.f_v!r}')
        if self.Lm ** 2 >= self.Ls * self.Lr:
            raise ValueError(f'{prefix}.Lm: Lm^2 must be < Ls*Lr (sigma > 0), '
                             f'got Lm^2={self.Lm ** 2:.6g} >= Ls*Lr={self.Ls * self.Lr:.6g}')

    def coefficients(self, Rs_factor: float = 1.0, Rr_factor: float = 1.0) -> 'MotorCoeffs':
        """Paper eq. 5 coefficients, optionally with scaled resistances (paper section 6)."""
        return MotorCoeffs.from_params(self, self.Rs * Rs_factor, self.Rr * Rr_factor)


@dataclass(frozen=True)
class MotorCoeffs:
    """Paper eq. 5: a1..a5, g = g1 = g2, plus sigma, Tr and the torque constant.

    a1 = -(Rs + Rr Lm^2/Lr^2)/(sigma Ls), a2 = Lm/(sigma Ls Lr Tr), a3 = Lm/(sigma Ls Lr),
    a4 = Lm/Tr, a5 = -1/Tr, g = 1/(sigma Ls), sigma = 1 - Lm^2/(Ls Lr), Tr = Lr/Rr.
    """

    Rs: float
    Rr: float
    Ls: float
    Lr: float
    Lm: float
    J: float
    p: int
    f_v: float
    sigma: float
    Tr: float
    a1: float
    a2: float
    a3: float
    a4: float
    a5: float
    g: float
    k_T: float  # T_e = k_T * (phi_ra i_sb - phi_rb i_sa), k_T = 3/2 p Lm/Lr

    @staticmethod
    def from_params(m: MotorParams, Rs: float, Rr: float) -> 'MotorCoeffs':
        sigma = 1.0 - m.Lm * m.Lm / (m.Ls * m.Lr)
        Tr = m.Lr / Rr
        sLs = sigma * m.Ls
        return MotorCoeffs(
            Rs=Rs, Rr=Rr, Ls=m.Ls, Lr=m.Lr, Lm=m.Lm, J=m.J, p=m.p, f_v=m.f_v,
            sigma=sigma, Tr=Tr,
            a1=-(Rs + Rr * m.Lm * m.Lm / (m.Lr * m.Lr)) / sLs,
            a2=m.Lm / (sLs * m.Lr * Tr),
            a3=m.Lm / (sLs * m.Lr),
            a4=m.Lm / Tr,
            a5=-1.0 / Tr,
            g=1.0 / sLs,
            k_T=1.5 * m.p * m.Lm / m.Lr,
        )
