"""The modules' joints as one simulated snake: the emulator's hardware-in-the-loop body.

A plug-in of ``snake_hw_bridge``'s module emulator (entry-point group
``snake_hw_bridge.emulator_bodies``, name ``dynamics``, registered in this package's
setup.py, as python-can's interfaces register in ``can.interfaces``): the bridge never
imports the simulator, the simulator implements the bridge's body interface
(:class:`snake_hw_bridge.core.servo_model.JointBody`). The emulator's default body
(:class:`snake_hw_bridge.core.servo_model.ServoBank`) drives every joint against a
fixed load of its own. Here all joints belong to one
:class:`snake_sim.core.SnakeStepper` in servo mode on a named surface, so each
module reports the position, velocity and servo torque of the simulated snake
crawling under the setpoints: the links couple the joints and the ground
friction loads them, as on the robot.

Time: the stepper runs at a fixed physics rate. The emulator calls
:meth:`DynamicsBody.advance` at every SYNC and every emulator tick with the time
elapsed; the whole physics steps that fit are run and the rest is carried over,
so the body steps once per ``dt`` of emulator time and lags it by less than one step.

Firmware (as in :class:`.servo_model.JointBody`): a setpoint's position moves on
with its velocity for ``interpolation_horizon_s``. A module that is not driving
(disabled, watchdog stop, e-stop, fault) holds: its joint gets a zero-velocity
reference at the pose it had when it stopped driving. Not ``SnakeStepper.hold()``,
which holds every joint at once: modules stop one by one (a faulted module among
enabled ones), and for all of them stopping together the two are the same law.
The stepper has no per-joint torque-off, so a limp module holds here too, and an
e-stop brakes within the servo's torque limit rather than at once.
"""
from __future__ import annotations

import numpy as np

from snake_hw_bridge.core.servo_model import INTERPOLATION_HORIZON_S, Drive, JointBody

from .core import SnakeStepper

# A float sum of exact multiples of dt must not lose a step to rounding.
_STEP_TOLERANCE = 1e-6    # of one physics step


class DynamicsBody(JointBody):
    """The joints of ``stepper`` (a reset ``SnakeStepper``) driven by the module firmware.

    ``q``, ``dq``, ``tau`` are the stepper's joint positions (rad), velocities (rad/s)
    and servo torques (N*m) after its last step; ``hold_q`` (rad) the pose each
    non-driving joint is held at; ``steps`` the physics steps run.
    """

    def __init__(self, stepper: SnakeStepper, *, surface_name: str = 'its surface',
                 interpolation_horizon_s: float = INTERPOLATION_HORIZON_S):
        super().__init__(stepper.n_joints, interpolation_horizon_s)
        self.stepper = stepper
        self.dt = stepper.dt
        self.steps = 0
        self._unstepped_s = 0.0
        self._read_state()
        self.hold_q = np.array(self.q)
        # The stepper accounts every physics step itself (what sim_node publishes too).
        self.interval_means = stepper.interval_means
        self.summary = (f'dynamics: the joints of one simulated snake (snake_sim SnakeStepper, '
                        f'servo mode) on {surface_name}, {1.0 / self.dt:g} Hz physics')

    @classmethod
    def from_description(cls, description, surface: str | None = None, *,
                         physics_rate_hz: float, friction: str = 'viscous',
                         paper_torque: bool = False) -> DynamicsBody:
        """The robot of ``description`` on its surface ``surface`` (None or '' = the
        default; DescriptionError if unknown), straight and at rest, stepped at
        ``physics_rate_hz`` (Hz); ``friction``, ``paper_torque`` as for SnakeStepper."""
        ground = description.surface(surface or None)
        stepper = SnakeStepper(description, ground, dt=1.0 / physics_rate_hz, friction=friction,
                               paper_torque=paper_torque)
        return cls(stepper, surface_name=f'{ground.name} (C_T {ground.c_t:g}, C_N {ground.c_n:g} '
                                         f'1/s, {friction})')

    def set_drive(self, index, drive: Drive) -> None:
        stopping = (self.drive[index] == Drive.ACTIVE) & (drive != Drive.ACTIVE)
        self.hold_q[index] = np.where(stopping, self.q[index], self.hold_q[index])
        super().set_drive(index, drive)

    def advance(self, dt: float) -> None:
        if dt <= 0:
            return
        self._unstepped_s += dt
        steps = int(self._unstepped_s / self.dt + _STEP_TOLERANCE)
        if steps == 0:
            return
        self._unstepped_s -= steps * self.dt
        driving = self.drive == Drive.ACTIVE
        for _ in range(steps):
            q_ref, dq_ref = self._aged_reference(self.dt)
            self.stepper.step(np.where(driving, q_ref, self.hold_q), np.where(driving, dq_ref, 0.0))
        self.steps += steps
        self._read_state()

    @property
    def state_lag_s(self) -> float:
        """s of emulator time not stepped yet (less than one physics step)."""
        return self._unstepped_s

    def base_motion(self):
        """The simulated snake's ``base_link`` pose and velocity in ``odom`` (REP-105)."""
        state = self.stepper.state
        return (tuple(float(v) for v in state.base_pose),
                tuple(float(v) for v in state.base_velocity))

    def _read_state(self) -> None:
        state = self.stepper.state
        self.q, self.dq, self.tau = state.joint_positions, state.joint_velocities, state.joint_efforts


def dynamics_body(description, *, surface: str | None = None,
                  physics_rate_hz: float) -> DynamicsBody:
    """The ``dynamics`` body (the emulator's entry point, see
    :func:`snake_hw_bridge.core.emulator.make_body`): the robot of ``description`` on
    its surface ``surface`` (None or '' = the default) at ``physics_rate_hz`` Hz."""
    return DynamicsBody.from_description(description, surface, physics_rate_hz=physics_rate_hz)
