"""Ground friction on each link, integrated along the link (the paper's Eq. 7-13, corrected).

Everything here works in a link's own frame: ``v_t`` (m/s) is the CM velocity
along the link (towards the head), ``v_n`` (m/s) across it (to the left),
``omega`` (rad/s) the link's angular velocity. A point at distance ``s`` from
the CM (along the link, ``s`` in [-L/2, L/2]) moves with ``(v_t, v_n + s*omega)``.

Viscous (the paper's model, per unit mass, Eq. 9): ``df = -[C_T v_t, C_N v_n(s)] dm``.
Integrated over a uniform link with ``dm = m/L ds``:

    f_t = -C_T m v_t,  f_n = -C_N m v_n,  tau_cm = -C_N (m L^2/12) omega.

Rotated to the world frame this is ``f = -m (c^2 C_T + s^2 C_N, ...) V``, the
corrected Eq. 11 (the paper prints ``c^2 C_T - s^2 C_N``, which would inject
energy), and the torque is about the CM, i.e. over ``[-L/2, L/2]``; the paper's
Eq. 13 integrates over ``[0, L]`` and prints ``m L^2/3`` (``paper_torque=True``
reproduces it). Friction power is ``f_t v_t + f_n v_n + tau_cm omega <= 0``.

Coulomb (dry, ``kind='coulomb'``): a normal load ``dN = g dm`` and an anisotropic
force opposing the sliding direction, smoothly regularised near zero speed:

    df = -dN [mu_t v_t, mu_n v_n(s)] / sqrt(v_t^2 + v_n(s)^2 + v_reg^2),

integrated by Gauss-Legendre quadrature along the link (no closed form).
Its power is ``-dN (mu_t v_t^2 + mu_n v_n^2)/sqrt(...) <= 0``, and for
``mu_t = mu_n`` it is isotropic Coulomb friction of magnitude ``mu g dm``.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

FRICTION_KINDS = ('viscous', 'coulomb')


@dataclasses.dataclass(frozen=True, eq=False)
class FrictionModel:
    """c_t, c_n: 1/s, viscous coefficients per unit mass; mu_t, mu_n: Coulomb coefficients.

    kind: 'viscous' or 'coulomb'. paper_torque: use the paper's printed
    ``C_N m L^2/3`` torque instead of the CM value ``m L^2/12`` (viscous only).
    v_reg: m/s, Coulomb regularisation speed (the force reaches 71 % of mu*N at
    |v| = v_reg); keep ``mu*g/v_reg*dt`` below ~1 for the fixed-step integrators.
    quadrature_points: Gauss-Legendre points per link (Coulomb only).
    """
    c_t: float
    c_n: float
    mu_t: float = 0.0
    mu_n: float = 0.0
    kind: str = 'viscous'
    paper_torque: bool = False
    v_reg: float = 0.02
    quadrature_points: int = 4

    def __post_init__(self):
        if self.kind not in FRICTION_KINDS:
            raise ValueError(f'friction kind must be one of {FRICTION_KINDS}, got {self.kind!r}')
        for name in ('c_t', 'c_n', 'mu_t', 'mu_n'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be a finite number >= 0, got {value!r}')
        if not self.v_reg > 0:
            raise ValueError(f'v_reg must be > 0, got {self.v_reg!r}')
        if self.quadrature_points < 1:
            raise ValueError(f'quadrature_points must be >= 1, got {self.quadrature_points!r}')
        nodes, weights = np.polynomial.legendre.leggauss(self.quadrature_points)
        object.__setattr__(self, '_unit_nodes', nodes / 2.0)       # fraction of L from the CM
        object.__setattr__(self, '_unit_weights', weights / 2.0)   # fraction of the mass

    @classmethod
    def from_surface(cls, surface, kind: str = 'viscous', **options) -> FrictionModel:
        """From a :class:`snake_description.description.Surface` (c_t, c_n, mu_t, mu_n)."""
        return cls(c_t=surface.c_t, c_n=surface.c_n, mu_t=surface.mu_t, mu_n=surface.mu_n,
                   kind=kind, **options)

    @property
    def is_linear(self) -> bool:
        """True when the force is linear in the velocities (viscous)."""
        return self.kind == 'viscous'

    def torque_factor(self, link_length: float) -> float:
        """m^2: tau_cm = -C_N * m * factor * omega (L^2/12 about the CM, or the paper's L^2/3)."""
        return link_length ** 2 / (3.0 if self.paper_torque else 12.0)

    def link_force_terms(self, model, v_t, v_n, omega):
        """Friction on every link, in its frame: ``(f_t, f_n, tau_cm)``.

        Inputs (m/s, m/s, rad/s) of any common shape; outputs N, N, N*m about the
        link's CM, of the same shape.
        """
        m = model.link_mass
        if self.kind == 'viscous':
            return (-m * self.c_t * v_t, -m * self.c_n * v_n,
                    -m * self.c_n * self.torque_factor(model.link_length) * omega)
        s = self._unit_nodes * model.link_length                    # m from the CM
        v_t_j = v_t[..., None]
        v_n_j = v_n[..., None] + omega[..., None] * s
        load = (m * model.gravity) * self._unit_weights             # N at each point
        scale = load / np.sqrt(v_t_j * v_t_j + v_n_j * v_n_j + self.v_reg ** 2)
        f_n_j = -self.mu_n * scale * v_n_j
        return -self.mu_t * v_t * scale.sum(axis=-1), f_n_j.sum(axis=-1), f_n_j @ s

    def link_forces(self, model, v_t, v_n, omega):
        """:meth:`link_force_terms` and the friction power (W, never positive), same shape."""
        f_t, f_n, tau = self.link_force_terms(model, v_t, v_n, omega)
        # The distributed force's power too: v_t is uniform along a link and
        # v_n(s) = v_n + omega * s, so the sum of f . v over its points is this.
        return f_t, f_n, tau, f_t * v_t + f_n * v_n + tau * omega
