"""Vehicle parameters (paper Table 1 symbols) and the wheel inertia referred to the shaft.

Shared model parameters, like ``motor_params``: the EV node simulates the vehicle with them
(imftc_ev.vehicle, eq. 12-18, where the values are explained), and the plant, the observers and
the controller add the wheel inertia referred to the shaft (J_w / G^2) to the motor's J (the
drive-train model, ``scenario.BaseScenario.drive_model``). They live in the bottom layer so that
no middle package imports another one for them (docs/architecture.md, layers).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from imftc_common.checks import finite_number


@dataclass(frozen=True)
class VehicleParams:
    """EV parameters (paper Table 1 symbols; values: scaled vehicle, see module docstring).

    ``grade_percent`` is the road grade in PERCENT (rise/run * 100; uphill positive),
    alpha = atan(grade_percent/100). ``G`` is the gear ratio: motor speed = G * wheel speed.
    ``n_driven`` identical driven corners share the traction; ``load_share`` is the fraction of
    the vehicle weight carried by each driven wheel (N = load_share M_v g cos(alpha)).
    ``D = 0`` is allowed (frictionless surface, mu = 0; used for coast-down tests).
    """

    M_v: float = 120.0           # vehicle mass (kg)
    R_w: float = 0.25            # wheel radius (m)
    J_w: float = 0.12            # wheel inertia (kg m^2), referred to the shaft as J_w/G^2
    G: float = 6.0               # gear ratio: omega_motor = G * omega_w
    rho: float = 1.2             # air density (kg/m^3)
    Cd: float = 0.4              # drag coefficient (-)
    A_f: float = 0.8             # frontal area (m^2)
    C_rr: float = 0.015          # rolling-resistance coefficient (-)
    grade_percent: float = 0.0   # road grade (%), uphill positive
    k_sf: float = 1.0            # Stokes (viscous) friction coefficient (N s/m)
    g: float = 9.81              # gravity (m/s^2)
    B: float = 10.0              # Magic Formula stiffness factor (dry asphalt)
    C: float = 1.9               # Magic Formula shape factor
    D: float = 1.0               # Magic Formula peak factor (peak friction coefficient)
    E: float = 0.97              # Magic Formula curvature factor
    n_driven: int = 4            # identical driven corners (one motor each)
    load_share: float = 0.25     # fraction of the weight on each driven wheel
    v_eps: float = 0.5           # slip guard speed (m/s), see module docstring
    v_roll: float = 0.01         # rolling-resistance smooth-sign speed (m/s), tanh(V/v_roll)

    def validate(self, prefix: str = 'vehicle') -> None:
        """Raise ValueError('vehicle.<key>: reason') for impossible values. Not in the paper."""
        def num(key):
            return finite_number(getattr(self, key), f'{prefix}.{key}')

        for key in ('M_v', 'R_w', 'G', 'g', 'B', 'C', 'v_eps', 'v_roll'):
            if not num(key) > 0:
                raise ValueError(f'{prefix}.{key}: must be > 0, got {getattr(self, key)!r}')
        for key in ('J_w', 'rho', 'Cd', 'A_f', 'C_rr', 'k_sf', 'D'):
            if not num(key) >= 0:
                raise ValueError(f'{prefix}.{key}: must be >= 0, got {getattr(self, key)!r}')
        if num('C') > 2.0:
            raise ValueError(f'{prefix}.C: Magic Formula shape factor must be in (0, 2] so the '
                             f'force keeps its sign beyond the peak, got {self.C!r}')
        if num('E') > 1.0:
            raise ValueError(f'{prefix}.E: Magic Formula curvature factor must be <= 1, '
                             f'got {self.E!r}')
        if abs(num('grade_percent')) > 100.0:
            raise ValueError(f'{prefix}.grade_percent: |grade| must be <= 100 % (45 deg), '
                             f'got {self.grade_percent!r}')
        if isinstance(self.n_driven, bool) or not isinstance(self.n_driven, int) \
                or self.n_driven < 1:
            raise ValueError(f'{prefix}.n_driven: must be an integer >= 1, got {self.n_driven!r}')
        if not (0.0 < num('load_share') <= 1.0):
            raise ValueError(f'{prefix}.load_share: must be in (0, 1], got {self.load_share!r}')
        if self.n_driven * self.load_share > 1.0 + 1e-9:
            raise ValueError(f'{prefix}.load_share: n_driven * load_share must be <= 1 (the '
                             f'driven wheels cannot carry more than the vehicle weight), got '
                             f'{self.n_driven} * {self.load_share} = '
                             f'{self.n_driven * self.load_share:.6g}')

    @property
    def grade_rad(self) -> float:
        """Road inclination alpha = atan(grade_percent/100) (rad); enters eq. 17 (F_pr, F_ro)."""
        return math.atan(self.grade_percent / 100.0)

    @property
    def normal_load(self) -> float:
        """N on one driven wheel: load_share M_v g cos(alpha) (N). Paper eq. 15 / Table 1 'N'."""
        return self.load_share * self.M_v * self.g * math.cos(self.grade_rad)


def shaft_inertia(params: VehicleParams) -> float:
    """Wheel inertia referred to the motor shaft, J_w / G^2 (kg m^2).

    Paper eq. 12 referred through the gear (module docstring). The motor plant must ADD this to
    the motor inertia J; it is not part of the load torque returned by ``Vehicle.step``.
    """
    return params.J_w / (params.G * params.G)
