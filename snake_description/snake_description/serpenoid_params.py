"""A serpenoid gait's parameters (the paper's Eq. 1), as every package reads them.

The gait node publishes them in its /diagnostics status, the report segments a
bag by them and the study sweeps them; the wave itself is
:mod:`snake_gait.core.serpenoid`, which re-exports this class. Here, not in
snake_gait, so that snake_energy reads a gait's status without depending on
the gait generator (snake_gait depends on snake_energy).
"""
from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class SerpenoidParams:
    """The shape and speed of a serpenoid gait.

    alpha: rad, half the joint amplitude (joints swing +/- 2*alpha).
    beta: rad, phase lag between adjacent joints.
    gamma: rad, constant joint offset (turning; 0 = straight).
    omega: rad/s, temporal frequency of the wave.
    """
    alpha: float
    beta: float
    gamma: float = 0.0
    omega: float = 0.0

    def __post_init__(self):
        for name in ('alpha', 'beta', 'gamma', 'omega'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f'{name} must be a finite number, got {value!r}')
        if self.alpha < 0:
            raise ValueError(f'alpha must be >= 0, got {self.alpha}')

    @classmethod
    def from_abc(cls, a: float, b: float, c: float, n_links: int, omega: float = 0.0):
        """The paper's Eq. 2: alpha = a*|sin(beta/2)|, beta = b/n, gamma = -c/n."""
        if n_links < 2:
            raise ValueError(f'n_links must be >= 2, got {n_links}')
        beta = b / n_links
        return cls(alpha=a * abs(math.sin(beta / 2.0)), beta=beta, gamma=-c / n_links,
                   omega=omega)

    @property
    def joint_amplitude(self) -> float:
        """rad, the peak of |phi_i - gamma|: 2*alpha."""
        return 2.0 * self.alpha

    @property
    def period(self) -> float:
        """s, one gait cycle 2*pi/|omega| (inf when omega = 0)."""
        return math.inf if self.omega == 0 else 2.0 * math.pi / abs(self.omega)

    def peak_joint_velocity(self) -> float:
        """rad/s, max |dphi_i/dt| = 2*alpha*|omega|."""
        return 2.0 * self.alpha * abs(self.omega)
