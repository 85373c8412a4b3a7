"""A bank of joint servos as the module emulator runs them (NumPy, ROS-free).

Each servo drives a rigid load with the description's servo law, the simulator's
too (:mod:`snake_description.servo_law`: PD, clamped to the torque-speed envelope)::

    tau = clip(kp*(q_ref - q) + kd*(dq_ref - dq), lower(dq), upper(dq))
    J * ddq = tau - b * dq,         |dq| <= velocity_limit,  |q| <= position_limit

J is the load's inertia about the joint and b a viscous stand-in for ground
friction, so the reported torque is the one the motor would need. Between two
setpoints the firmware moves the position reference on with the velocity
setpoint (linear interpolation, as a drive's interpolated position mode does),
for at most ``interpolation_horizon_s``, so a lost host does not drag it far.
The horizon is five periods of the 100 Hz control loop, half the 100 ms
watchdog: a horizon of one period (the old 10 ms) froze the reference for the
rest of every late SYNC's gap, and the kd term then braked a joint moving at
4 rad/s with ~2 N*m, so the torque fed back at each SYNC (sampled at the end of
the gap) was the braking one and the mean of tau*dq came out negative (-0.8 W
per joint at 100 Hz with 10 % jitter, where the load takes b<dq^2> = +0.44 W).
Integrated
by backward Euler on the linear PD-and-damping part (torque at the new state;
when that torque leaves the envelope, the envelope's bound, a line in the new
speed, against implicit damping) at a
fixed sub-step: this runs for every module at the control rate in real time,
and the torque and speed saturations make the right-hand side non-smooth,
where scipy's adaptive solvers would crawl. Backward Euler is stable at any
sub-step (explicit Euler needs h < 2J/(kd + b), ~5 ms here), so a late call
integrates at most ``MAX_SUBSTEPS`` sub-steps: a slow machine (a Python emulator
under software emulation) loses accuracy over a long gap, not stability, and the
cost of a call stays bounded instead of growing with the lateness it causes.

:class:`JointBody` is what the emulator drives: the firmware's part (references,
their interpolation, drive modes) for any body model. :class:`ServoBank` is the
default body; snake_sim's plug-in ``snake_sim.emulator_body.DynamicsBody`` couples
the joints through the simulated snake instead.
"""
from __future__ import annotations

import abc
import dataclasses
import enum

import numpy as np

from snake_description.interval_means import IntervalMeans
from snake_description.servo_law import ServoLaw

INTERPOLATION_HORIZON_S = 0.05   # s, the firmware moves a reference on this long at most
MAX_SUBSTEPS = 40                # per advance() call; longer gaps take longer sub-steps


class Drive(enum.IntEnum):
    """What a module's motor does."""
    LIMP = 0      # no torque: the load coasts against its damping
    ACTIVE = 1    # PD towards the reference
    BRAKE = 2     # held where it is (e-stop brake)


@dataclasses.dataclass(frozen=True)
class ServoParams:
    kp: float              # N*m/rad
    kd: float              # N*m*s/rad
    torque_limit: float    # N*m
    velocity_limit: float  # rad/s
    position_limit: float  # rad
    inertia: float         # kg*m^2, load about the joint (+ reflected rotor inertia)
    damping: float         # N*m*s/rad, viscous load
    max_substep_s: float = 5e-4
    interpolation_horizon_s: float = INTERPOLATION_HORIZON_S

    @property
    def law(self) -> ServoLaw:
        """The servo law of these gains and limits (the simulator's)."""
        return ServoLaw(self.kp, self.kd, self.torque_limit, self.velocity_limit)

    @classmethod
    def from_description(cls, description, damping: float = 0.05,
                         max_substep_s: float = 5e-4) -> ServoParams:
        """A module's load: the next link as a rod pivoting at the joint, m*L^2/3."""
        link = description.link
        inertia = link.mass * link.length ** 2 / 3.0 + description.servo.rotor_inertia
        return cls(description.servo.kp, description.servo.kd, description.limits.torque,
                   description.limits.velocity, description.limits.position, inertia, damping,
                   max_substep_s)


class JointBody(abc.ABC):
    """``n`` joints as the modules' firmware sees them (the emulator's body interface).

    State ``q`` (rad), ``dq`` (rad/s), ``tau`` (N*m, the motor torque of the last
    step), joint order. Per joint: the last setpoint ``q_ref``/``dq_ref`` and its age,
    and the ``drive`` mode. Subclasses integrate the body in :meth:`advance`, pass
    every integration step to ``interval_means.add``, and say what they are in
    ``summary`` (one line, for the log).

    What FEEDBACK reports: ``interval_means``, the velocity and torque averaged over
    the time since the previous SYNC (:mod:`snake_description.interval_means` says why);
    its ``work_j`` and ``time_s`` are the motors' input work on the body and the time
    integrated, the ground truth a power measurement through the bus is checked against.
    """

    summary: str

    def __init__(self, n: int, interpolation_horizon_s: float = INTERPOLATION_HORIZON_S):
        self.interpolation_horizon_s = interpolation_horizon_s
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self.tau = np.zeros(n)
        self.q_ref = np.zeros(n)        # rad, at the last setpoint
        self.dq_ref = np.zeros(n)       # rad/s
        self.ref_age = np.zeros(n)      # s since the last setpoint
        self.drive = np.full(n, Drive.LIMP, dtype=int)
        self.interval_means = IntervalMeans(n)

    def set_reference(self, index, q_ref, dq_ref) -> None:
        self.q_ref[index], self.dq_ref[index], self.ref_age[index] = q_ref, dq_ref, 0.0

    def hold(self, index) -> None:
        """Reference = where the joint is, zero velocity (bumpless enable)."""
        self.set_reference(index, self.q[index], 0.0)

    def set_drive(self, index, drive: Drive) -> None:
        self.drive[index] = drive

    @abc.abstractmethod
    def advance(self, dt: float) -> None:
        """Integrate ``dt`` seconds with the current references and drive modes."""

    @property
    def state_lag_s(self) -> float:
        """s the state (q, dq, tau) lags the time the body was last advanced to (0: none)."""
        return 0.0

    def base_motion(self) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
        """((x m, y m, yaw rad), (vx m/s, vy m/s, yaw rate rad/s)) of the robot's
        ``base_link`` in ``odom`` (REP-105), for a body that moves the whole robot
        (what a lab's motion capture would measure); None for one that does not."""
        return None

    def _aged_reference(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Age the references by ``h`` s: the interpolated (rad, rad/s) at the new age."""
        self.ref_age += h
        horizon = self.interpolation_horizon_s
        moving = self.ref_age <= horizon
        return (self.q_ref + self.dq_ref * np.minimum(self.ref_age, horizon),
                np.where(moving, self.dq_ref, 0.0))


class ServoBank(JointBody):
    """``n`` independent servos, each on the fixed load of ``params``."""

    def __init__(self, n: int, params: ServoParams):
        super().__init__(n, params.interpolation_horizon_s)
        self.params = params
        self.law = params.law
        self.summary = (f'servo: each module a PD servo on a fixed load '
                        f'(J {params.inertia:.3g} kg*m^2, b {params.damping:g} N*m*s/rad)')

    def advance(self, dt: float) -> None:
        if dt <= 0:
            return
        p = self.params
        steps = min(MAX_SUBSTEPS, max(1, int(np.ceil(dt / p.max_substep_s))))
        h = dt / steps
        active = self.drive == Drive.ACTIVE
        brake = self.drive == Drive.BRAKE
        # Backward Euler: J*(dq' - dq)/h = kp*(q_ref - q - h*dq') + kd*(dq_ref - dq') - b*dq'
        pd_denominator = 1.0 + h * (p.kd + p.damping) / p.inertia + h * h * p.kp / p.inertia
        damping_denominator = 1.0 + h * p.damping / p.inertia
        for _ in range(steps):
            q_ref, dq_ref = self._aged_reference(h)
            dq = (self.dq + h / p.inertia * (p.kp * (q_ref - self.q) + p.kd * dq_ref)) \
                / pd_denominator
            tau = p.kp * (q_ref - self.q - h * dq) + p.kd * (dq_ref - dq)
            # The envelope's segments at the old speed, as lines in the new one: where the PD
            # torque leaves it, the bound (a + b dq') against implicit damping; limp: none.
            u0, u1, l0, l1 = self.law.bound_lines(self.dq)
            above, below = tau > u0 + u1 * dq, tau < l0 + l1 * dq
            bound_a = np.where(active, np.where(above, u0, l0), 0.0)
            bound_b = np.where(active, np.where(above, u1, l1), 0.0)
            bounded = (self.dq + h * bound_a / p.inertia) \
                / (damping_denominator - h * bound_b / p.inertia)
            pd_holds = active & ~above & ~below
            dq = np.where(pd_holds, dq, bounded)
            tau = np.where(pd_holds, tau, bound_a + bound_b * dq)
            dq = np.clip(np.where(brake, 0.0, dq), -p.velocity_limit, p.velocity_limit)
            q = self.q + h * dq
            at_stop = np.abs(q) > p.position_limit
            self.q = np.clip(q, -p.position_limit, p.position_limit)
            self.dq = np.where(at_stop, 0.0, dq)
            self.tau = tau
            self.interval_means.add(h, self.dq, tau)
