"""Fixed-step servo-mode simulation of one snake, for the ROS sim node.

The node owns time: it calls :meth:`SnakeStepper.step` once per ``dt`` with the
joint reference for the end of the step (or :meth:`SnakeStepper.step_many` with a
block of references for several steps), and reads :attr:`SnakeStepper.state` when it
publishes. The integrator (:mod:`.integrators`, second order) takes the servo law as
the trapezoid over the step: the step starts from the previous step's reference (on
the first step after :meth:`SnakeStepper.reset`, from the step's own). ROS-free, SI
units throughout.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from snake_description.interval_means import IntervalMeans

from . import chain
from .friction import FrictionModel
from .integrators import ServoStepWorkspace
from .model import SnakeModel, absolute_from_generalized
from .servo import ServoModel


def _frozen(array) -> np.ndarray:
    out = np.array(array, dtype=float)
    out.setflags(write=False)
    return out


@dataclasses.dataclass(frozen=True)
class SnakeState:
    """A snapshot of the simulated snake (read-only arrays, SI units).

    t: s since reset.
    joint_positions, joint_velocities: rad, rad/s, shape (n_joints,), joint_1 (tail) first.
    joint_efforts: N*m, the servo torque at t: the servo law at the current joint state
        and the last step's end reference (0 after reset).
    base_pose: [x, y, heading] of link 1's frame = the URDF ``base_link``: the tail
        tip (m) and link 1's heading (rad, unwrapped, CCW from world x).
    base_velocity: [vx, vy, yaw rate] of that frame: world-frame m/s of the tail tip, rad/s.
    com_position, com_velocity: m, m/s, shape (2,), centre of mass of the whole body.
    heading: rad, mean body heading = mean of the n link headings (unwrapped).
    heading_rate: rad/s, its time derivative (mean link angular velocity).
    link_poses: (n_links, 3) [x, y, theta] of each link's CM, tail first.
    power_in: W, mechanical input power sum(tau_i * dphi_i/dt) (negative when braking).
    power_loss: W, friction dissipation P_L (>= 0).
    kinetic_energy: J, translation plus rotation of every link (plus rotor inertia).
    """
    t: float
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    joint_efforts: np.ndarray
    base_pose: np.ndarray
    base_velocity: np.ndarray
    com_position: np.ndarray
    com_velocity: np.ndarray
    heading: float
    heading_rate: float
    link_poses: np.ndarray
    power_in: float
    power_loss: float
    kinetic_energy: float


class SnakeStepper:
    """Fixed-step servo-mode simulation for the sim node (SI units).

    description: a ``SnakeDescription`` (geometry, servo gains and limits);
    surface: a ``Surface`` (c_t, c_n in 1/s; mu_t, mu_n). dt: s, the fixed step.
    friction: 'viscous' or 'coulomb'; paper_torque: the paper's ``m L^2/3``
    friction torque instead of the CM value ``m L^2/12``.
    """

    def __init__(self, description, surface, *, dt=1e-3, friction='viscous', paper_torque=False):
        if not (isinstance(dt, (int, float)) and 0.0 < dt <= 0.05):
            raise ValueError(f'dt must be in (0, 0.05] s, got {dt!r}')
        self.model = SnakeModel.from_description(description)
        self.friction = FrictionModel.from_surface(surface, kind=friction,
                                                   paper_torque=paper_torque)
        self.servo = ServoModel.from_description(description)
        self.dt = float(dt)
        self._workspace = ServoStepWorkspace(self.model, self.friction, self.servo, self.dt)
        self.reset()

    def set_ground(self, surface) -> None:
        """Put the snake on another ground now (a ``Surface``, as for the constructor), the
        friction kind and torque convention kept; the state goes on from where it is."""
        self.friction = dataclasses.replace(self.friction, c_t=surface.c_t, c_n=surface.c_n,
                                            mu_t=surface.mu_t, mu_n=surface.mu_n)
        self._workspace = ServoStepWorkspace(self.model, self.friction, self.servo, self.dt)
        self._state = None

    @property
    def n_joints(self) -> int:
        return self.model.n_joints

    def reset(self, joint_positions=None, base_pose=(0.0, 0.0, 0.0), *, reference=None) -> None:
        """Put the snake at rest: joints at ``joint_positions`` (rad, default straight),
        link 1's frame (the tail tip) at ``base_pose`` = (x m, y m, heading rad).
        reference: ``(q_ref, dq_ref)`` (rad, rad/s) in effect now, where the first step's
        reference starts (default: that step's own reference)."""
        q = np.zeros(self.model.nq)
        q[:3] = self._vector(base_pose, 3, 'base_pose')
        if joint_positions is not None:
            q[3:] = self._vector(joint_positions, self.n_joints, 'joint_positions')
        if reference is not None:
            reference = (self._vector(reference[0], self.n_joints, 'reference q_ref'),
                         self._vector(reference[1], self.n_joints, 'reference dq_ref'))
        self._z = absolute_from_generalized(q)
        self._zd = self._zd_prev = np.zeros(self.model.nv)
        self._tau = np.zeros(self.n_joints)
        # What /joint_states publishes (snake_description.interval_means): the means
        # over the steps since the node's last message.
        self.interval_means = IntervalMeans(self.n_joints)
        self._last_reference = reference     # (q_ref, dq_ref) of the last step
        self._t = 0.0
        self._hold_pose = None
        self._state = None

    def step(self, q_ref, dq_ref) -> None:
        """Advance one ``dt`` with the servos tracking ``q_ref`` (rad), ``dq_ref`` (rad/s), the
        reference at the end of the step (see the module docstring for its start)."""
        q_ref = self._reference(q_ref, (self.n_joints,), 'q_ref')
        dq_ref = self._reference(dq_ref, (self.n_joints,), 'dq_ref')
        self._hold_pose = None
        self._advance(q_ref, dq_ref)

    def step_many(self, q_refs, dq_refs) -> None:
        """Advance ``len(q_refs)`` steps of ``dt``, step k tracking ``q_refs[k]`` (rad),
        ``dq_refs[k]`` (rad/s) at its end, both of shape (k, n_joints): the same as calling
        :meth:`step` row by row, with the input checked once."""
        q_refs = np.asarray(q_refs, dtype=float)
        shape = (q_refs.shape[0] if q_refs.ndim == 2 else -1, self.n_joints)
        q_refs = self._reference(q_refs, shape, 'q_refs')
        dq_refs = self._reference(dq_refs, shape, 'dq_refs')
        self._hold_pose = None
        for q_ref, dq_ref in zip(q_refs, dq_refs):
            self._advance(q_ref, dq_ref)

    def hold(self) -> None:
        """Advance one ``dt`` with the servos holding the pose they had when holding began."""
        if self._hold_pose is None:
            self._hold_pose = np.diff(self._z[2:])
        self._advance(self._hold_pose, np.zeros(self.n_joints))

    def _advance(self, q_ref, dq_ref) -> None:
        q_start, dq_start = (q_ref, dq_ref) if self._last_reference is None else self._last_reference
        z, zd, tau = self._workspace.step(self._z, self._zd, q_ref, dq_ref, q_start, dq_start, self._zd_prev)
        if not math.isfinite(zd @ zd):           # NaN or inf anywhere (cheaper than isfinite().all())
            raise FloatingPointError(f'simulation diverged at t = {self._t:.4f} s')
        self._zd_prev, self._z, self._zd, self._tau = self._zd, z, zd, tau
        self.interval_means.add(self.dt, zd[3:] - zd[2:-1], tau)
        self._last_reference = (q_ref.copy(), dq_ref.copy())    # the caller may reuse its arrays
        self._t += self.dt
        self._state = None

    @property
    def state(self) -> SnakeState:
        if self._state is None:
            self._state = self._snapshot()
        return self._state

    def _snapshot(self) -> SnakeState:
        model, z, zd = self.model, self._z, self._zd
        theta = z[2:]
        cos, sin = np.cos(theta), np.sin(theta)
        vel = chain.link_velocities(model, zd, cos, sin)
        _, friction_power = chain.friction_force(model, self.friction, vel, cos, sin)
        rx, ry = chain.link_cm_positions(model, z, cos, sin)
        dphi = np.diff(zd[2:])
        kinetic = chain.kinetic_energy(model, vel) + 0.5 * self.servo.rotor_inertia * dphi @ dphi
        return SnakeState(
            t=self._t, joint_positions=_frozen(np.diff(theta)), joint_velocities=_frozen(dphi),
            joint_efforts=_frozen(self._tau), base_pose=_frozen(z[:3]), base_velocity=_frozen(zd[:3]),
            com_position=_frozen([rx.mean(), ry.mean()]),
            com_velocity=_frozen([vel.vx.mean(), vel.vy.mean()]),
            heading=float(theta.mean()), heading_rate=float(zd[2:].mean()),
            link_poses=_frozen(np.stack([rx, ry, theta], axis=-1)),
            power_in=float(self._tau @ dphi), power_loss=float(-friction_power),
            kinetic_energy=float(kinetic))

    @staticmethod
    def _vector(values, size: int, name: str) -> np.ndarray:
        """A finite float vector of shape (size,), copied."""
        return SnakeStepper._reference(values, (size,), name).copy()

    @staticmethod
    def _reference(values, shape: tuple, name: str) -> np.ndarray:
        """``values`` as a finite float array of ``shape`` (not copied: only read)."""
        array = np.asarray(values, dtype=float)
        if array.shape != shape:
            expected = ', '.join('k' if size < 0 else str(size) for size in shape)
            raise ValueError(f'{name} must have shape ({expected}{"," if len(shape) == 1 else ""}), '
                             f'got {array.shape}')
        if not all(map(math.isfinite, array.ravel().tolist())):   # ~3x cheaper than np.isfinite for (8,)
            raise ValueError(f'{name} must be finite, got {array}')
        return array
