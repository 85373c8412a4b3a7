"""Validated settings of the sim node, independent of ROS.

The node declares one ROS parameter per field (the defaults below), hands the
candidate values here on start-up and on every change, and returns the
``ValueError``'s message as the reason a change was refused.
"""
from __future__ import annotations

import dataclasses
import math

from snake_description.description import SnakeDescription, Surface
from snake_description.parameter_checks import number_in_range, settings_fields

from .friction import FRICTION_KINDS
from .stepper import SnakeStepper

# Parameters that can change while the node runs; the others shape the model
# and are read-only (restart the node to change them).
LIVE_PARAMETERS = ('real_time_factor', 'command_timeout_s', 'input_wait_s',
                   # the ground under the snake (a surface change at run time)
                   'surface', 'c_t', 'c_n')


@dataclasses.dataclass(frozen=True)
class SimSettings:
    """physics_rate_hz: fixed physics steps per simulated second.
    publish_rate_hz: /joint_states, /odom (and /clock) per simulated second;
        must divide physics_rate_hz.
    markers_rate_hz: body markers per wall second (0: none).
    diagnostics_rate_hz: /diagnostics per wall second.
    surface: a surface name from the description ('' = its default).
    c_t, c_n: 1/s, viscous coefficients overriding the surface's (0 = keep).
    friction: 'viscous' or 'coulomb'; paper_torque: the paper's m L^2/3
        friction torque instead of the CM value.
    links, link_length (m), link_mass (kg): model overrides (0 = description).
    real_time_factor: simulated seconds per wall second (> 0).
    publish_clock: publish /clock and stamp with sim time from 0 (others then
        run with use_sim_time: the sim stack's default); otherwise stamps are
        wall time from the first tick on, never re-anchored (a machine too slow
        for real time then stamps behind the wall clock).
    command_timeout_s: s without a trajectory before holding the pose.
    input_wait_s: s of wall time the sim waits, with publish_clock, for the next
        trajectory when the physics reaches its input horizon (the end of the last
        one, or two stream intervals past the newest: TrajectoryBuffer.
        stream_horizon_s; the gait, on the sim's /clock, is late on a busy machine),
        instead of running on and past it; sim time stands still meanwhile. 0 = never.
    """
    physics_rate_hz: float = 1000.0
    publish_rate_hz: float = 100.0
    markers_rate_hz: float = 10.0
    diagnostics_rate_hz: float = 1.0
    surface: str = ''
    c_t: float = 0.0
    c_n: float = 0.0
    friction: str = 'viscous'
    paper_torque: bool = False
    links: int = 0
    link_length: float = 0.0
    link_mass: float = 0.0
    real_time_factor: float = 1.0
    publish_clock: bool = False
    command_timeout_s: float = 0.5
    input_wait_s: float = 1.0

    @classmethod
    def defaults(cls) -> dict:
        return dataclasses.asdict(cls())

    @classmethod
    def from_mapping(cls, values: dict) -> SimSettings:
        """Build and check; raise ValueError naming the offending parameter."""
        merged = settings_fields(cls, values)
        settings = cls(**merged)
        settings._check()
        return settings

    def _check(self) -> None:
        number_in_range('physics_rate_hz', self.physics_rate_hz, 50.0, 20000.0)
        number_in_range('publish_rate_hz', self.publish_rate_hz, 1.0, self.physics_rate_hz)
        ratio = self.physics_rate_hz / self.publish_rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f'publish_rate_hz ({self.publish_rate_hz:g}) must divide '
                             f'physics_rate_hz ({self.physics_rate_hz:g})')
        number_in_range('markers_rate_hz', self.markers_rate_hz, 0.0, 100.0)
        number_in_range('diagnostics_rate_hz', self.diagnostics_rate_hz, 0.01, 100.0)
        for name in ('c_t', 'c_n', 'link_length', 'link_mass'):
            number_in_range(name, getattr(self, name), 0.0, math.inf)
        if self.friction not in FRICTION_KINDS:
            raise ValueError(f'friction must be one of {FRICTION_KINDS}, got {self.friction!r}')
        if isinstance(self.links, bool) or not isinstance(self.links, int) \
                or not (self.links == 0 or self.links >= 2):
            raise ValueError(f'links must be 0 (description) or an integer >= 2, '
                             f'got {self.links!r}')
        number_in_range('real_time_factor', self.real_time_factor, 1e-3, 1e3)
        number_in_range('command_timeout_s', self.command_timeout_s, 1e-3, 3600.0)
        number_in_range('input_wait_s', self.input_wait_s, 0.0, 60.0)

    @property
    def dt(self) -> float:
        """s per physics step."""
        return 1.0 / self.physics_rate_hz

    @property
    def steps_per_publish(self) -> int:
        return int(round(self.physics_rate_hz / self.publish_rate_hz))

    def robot(self, base: SnakeDescription) -> SnakeDescription:
        """The description with the model overrides applied."""
        return base.with_overrides(n_links=self.links or None, length=self.link_length or None,
                                   mass=self.link_mass or None)

    def ground(self, description: SnakeDescription) -> Surface:
        """The named surface (DescriptionError if unknown) with c_t/c_n overrides."""
        surface = description.surface(self.surface or None)
        return dataclasses.replace(surface, c_t=self.c_t or surface.c_t,
                                   c_n=self.c_n or surface.c_n)

    def stepper(self, description: SnakeDescription) -> SnakeStepper:
        """The dynamics core for ``description`` (already overridden) on this ground."""
        return SnakeStepper(description, self.ground(description), dt=self.dt,
                            friction=self.friction, paper_torque=self.paper_torque)
