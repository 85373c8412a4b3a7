"""The planar n-link snake as a constant model (geometry, mass) built from the description.

Coordinates (every public function uses these; SI units):

* generalised coordinates ``q = [x, y, theta_1, phi_1 .. phi_{n-1}]`` (nq = n + 2):
  ``(x, y)`` (m) is the tail tip, i.e. the origin of link 1's frame (the URDF's
  ``base_link``), ``theta_1`` (rad) the heading of link 1, ``phi_i`` (rad) joint i,
  link i+1 relative to link i, CCW positive. Joint 1 is at the tail; the paper's
  index i (from 1) is array index i - 1 here. ``v = dq/dt`` (nv = nq): the base
  velocity is world-frame ``(dx/dt, dy/dt)`` and ``dtheta_1/dt``.
* absolute coordinates ``z = [x, y, theta_1 .. theta_n]`` (the same length):
  ``theta_i`` is link i's heading in the world. ``z = T q`` with a constant ``T``,
  so the fast closed-form terms in :mod:`.chain` work in ``z`` and never need
  the joint-space transform.

Each link's frame sits at its tail-side joint with x along the link towards the
head; its centre of mass (CM) is at ``(L/2, 0)`` in that frame.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from snake_description.description import STANDARD_GRAVITY


@dataclasses.dataclass(frozen=True, eq=False)
class SnakeModel:
    """A uniform planar chain of ``n_links`` links.

    link_length: m, joint to joint; link_mass: kg; link_inertia: kg*m^2 about the
    link's CM (z axis); gravity: m/s^2, the Coulomb friction's normal load and the
    cost of transport (the description's, standard gravity by default).
    """
    n_links: int
    link_length: float
    link_mass: float
    link_inertia: float
    gravity: float = STANDARD_GRAVITY

    def __post_init__(self):
        if isinstance(self.n_links, bool) or not isinstance(self.n_links, int) or self.n_links < 2:
            raise ValueError(f'n_links must be an integer >= 2, got {self.n_links!r}')
        for name in ('link_length', 'link_mass', 'link_inertia', 'gravity'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive finite number, got {value!r}')
        n, L, m = self.n_links, self.link_length, self.link_mass
        # lever[i, k]: link i's CM lies at tail_tip + sum_k lever[i, k] * e_k, with
        # e_k the unit vector along link k; so d(r_i)/d(theta_k) = lever[i, k] * e_k^perp.
        lever = np.tril(np.full((n, n), L), -1) + np.eye(n) * (L / 2.0)
        coupling = m * lever.T @ lever
        consts = {
            'lever': lever,
            'lever_sums': lever.sum(axis=0),                       # m
            'coupling': coupling,                                  # kg*m^2
            'theta_inertia': coupling + np.eye(n) * self.link_inertia,
            # Joint j (array index) acts +tau on link j+1 and -tau on link j.
            'joint_map': np.eye(n, n - 1, -1) - np.eye(n, n - 1),
        }
        for key, value in consts.items():
            value.setflags(write=False)
            object.__setattr__(self, key, value)

    @classmethod
    def from_description(cls, description) -> SnakeModel:
        """The model of a :class:`snake_description.description.SnakeDescription`."""
        link = description.link
        return cls(n_links=description.n_links, link_length=link.length,
                   link_mass=link.mass, link_inertia=link.inertia_zz, gravity=description.gravity)

    @property
    def n_joints(self) -> int:
        return self.n_links - 1

    @property
    def nq(self) -> int:
        return self.n_links + 2

    @property
    def nv(self) -> int:
        return self.n_links + 2

    @property
    def total_mass(self) -> float:
        """kg."""
        return self.n_links * self.link_mass


def absolute_from_generalized(q: np.ndarray) -> np.ndarray:
    """z = [x, y, theta_1..theta_n] from q = [x, y, theta_1, phi_1..phi_{n-1}] (also for v, a)."""
    q = np.asarray(q, dtype=float)
    z = q.copy()
    z[..., 2:] = np.cumsum(q[..., 2:], axis=-1)
    return z


def generalized_from_absolute(z: np.ndarray) -> np.ndarray:
    """Inverse of :func:`absolute_from_generalized`."""
    z = np.asarray(z, dtype=float)
    q = z.copy()
    q[..., 3:] = np.diff(z[..., 2:], axis=-1)
    return q


def generalized_force_from_absolute(force_z: np.ndarray) -> np.ndarray:
    """Generalised force on q from one on z (``T^T f``: reverse cumulative sum over links)."""
    force_z = np.asarray(force_z, dtype=float)
    out = force_z.copy()
    out[..., 2:] = np.flip(np.cumsum(np.flip(force_z[..., 2:], -1), axis=-1), -1)
    return out
