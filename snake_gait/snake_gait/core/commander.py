"""Which gait the generator heads for: parameters, /cmd_vel, efficient mode, staleness.

ROS-free policy of the gait node (the node only translates parameters, messages
and log lines). Inputs, each with the node's clock time ``now_s`` (s):

- the settings (:class:`~snake_gait.core.settings.GaitSettings`) when they change:
  an explicit shape parameter takes control back from /cmd_vel;
- a velocity command (forward speed m/s along +x, yaw rate rad/s CCW, REP-103):
  ``gait_mode: manual`` turns it into omega and gamma with the description's
  linear calibration (:class:`~snake_gait.core.steering.LinearSteering`);
  ``gait_mode: efficient`` takes alpha, beta and omega for that speed from the
  energy study's gait map on the settings' surface, and gamma from the same
  yaw-rate formula (one formula for both modes);
- a tick: a command older than ``cmd_vel_timeout_s`` is stale, and the wave stops
  (manual) or goes back to ``target_speed`` (efficient).

Each returns a :class:`Decision`: the generator's new target (None: keep it) and
the warnings to log, already rate-limited here (a node logging them from one call
site could not throttle them apart).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable

from .gait_map import GaitMap, GaitMapError
from .serpenoid import SerpenoidParams
from .settings import GaitSettings
from .steering import LinearSteering

# Parameters that choose the gait's shape and speed directly.
SHAPE_PARAMETERS = frozenset({'alpha', 'beta', 'gamma', 'omega', 'a', 'b', 'c', 'shape_mode'})
# Parameters that re-target the efficient mode.
EFFICIENT_PARAMETERS = frozenset({'gait_mode', 'target_speed', 'surface'})
# s between repeats of one kind of warning (a publisher of bad commands repeats at its rate).
CMD_VEL_IGNORED_REPEAT_S = 1.0
RATIO_CLAMPED_REPEAT_S = 10.0


@dataclasses.dataclass(frozen=True)
class Decision:
    target: SerpenoidParams | None = None     # the generator's new target; None: keep
    warnings: tuple[str, ...] = ()


class GaitCommander:
    """The target gait from settings, velocity commands and time.

    ``description``: the robot (limits, gait calibration, surfaces);
    ``settings``: checked with :meth:`check` first; ``load_gait_map``: the map's
    loader (tests pass their own). ``target`` is the last target handed out.
    """

    def __init__(self, description, settings: GaitSettings,
                 load_gait_map: Callable[[], GaitMap] = GaitMap.load):
        self._desc = description
        self._load_gait_map = load_gait_map
        self._gait_map: GaitMap | None = None
        self.steering = LinearSteering(
            speed_per_omega=description.gait.speed_per_omega,
            yaw_rate_per_gamma=description.gait.yaw_rate_per_gamma,
            max_omega=description.gait.max_omega,
            max_gamma=description.limits.position / 2.0)
        self.check(settings)
        self.settings = settings
        self.target = settings.serpenoid(description.n_links)
        self.cmd_vel_stamp: float | None = None    # s, node clock, of the command in force
        self.cmd_vel_saturated = False
        self._last_warning_s: dict[str, float] = {}

    @property
    def cmd_vel_active(self) -> bool:
        return self.cmd_vel_stamp is not None

    def check(self, settings: GaitSettings) -> None:
        """Raise ValueError unless the surface exists and (efficient mode) the map loads."""
        self._desc.surface(settings.surface or None)
        if settings.gait_mode == 'efficient' and self._gait_map is None:
            try:
                self._gait_map = self._load_gait_map()
            except GaitMapError as error:
                raise ValueError(str(error)) from None

    # -- inputs -------------------------------------------------------------------
    def start(self, now_s: float) -> Decision:
        """The target at start: the settings' gait, or the map's for ``target_speed``."""
        if self.settings.gait_mode != 'efficient':
            return self._decide(self.target)
        target, _, warnings = self._efficient(self.settings.target_speed, 0.0, now_s)
        return self._decide(target, warnings)

    def apply_settings(self, settings: GaitSettings, changed: set[str],
                       now_s: float) -> Decision:
        """New (checked) settings; ``changed``: the names of the parameters that changed."""
        previous, self.settings = self.settings, settings
        target, warnings = None, ()
        if changed & SHAPE_PARAMETERS:
            self.cmd_vel_stamp = None
            target = settings.serpenoid(self._desc.n_links)
        if settings.gait_mode == 'efficient' and (
                changed & EFFICIENT_PARAMETERS or previous.gait_mode != 'efficient'):
            self.cmd_vel_stamp = None
            target, _, warnings = self._efficient(settings.target_speed, 0.0, now_s)
        return self._decide(target, warnings)

    def velocity_command(self, speed: float, yaw_rate: float, now_s: float) -> Decision:
        """A /cmd_vel: forward speed m/s, yaw rate rad/s."""
        try:
            if self.settings.gait_mode == 'efficient':
                target, saturated, warnings = self._efficient(speed, yaw_rate, now_s)
            else:
                omega, gamma, saturated = self.steering.command(speed, yaw_rate)
                target = dataclasses.replace(self.target, omega=omega, gamma=gamma)
                warnings = ()
                if saturated and not self.cmd_vel_saturated:
                    warnings = (f'/cmd_vel ({speed:g} m/s, {yaw_rate:g} rad/s) saturated: '
                                f'omega={omega:.3f} rad/s gamma={gamma:.3f} rad',)
        except ValueError as error:
            return Decision(warnings=self._throttled('ignored', f'/cmd_vel ignored: {error}',
                                                     now_s, CMD_VEL_IGNORED_REPEAT_S))
        self.cmd_vel_saturated = saturated
        self.cmd_vel_stamp = now_s
        return self._decide(target, warnings)

    def tick(self, now_s: float) -> Decision:
        """Time passes: a stale command gives the gait back to the parameters."""
        if self.cmd_vel_stamp is None or now_s - self.cmd_vel_stamp <= \
                self.settings.cmd_vel_timeout_s:
            return Decision()
        self.cmd_vel_stamp = None
        if self.settings.gait_mode == 'efficient':
            target, _, warnings = self._efficient(self.settings.target_speed, 0.0, now_s)
            return self._decide(target, (f'/cmd_vel stale: back to target_speed '
                                         f'{self.settings.target_speed:g} m/s', *warnings))
        return self._decide(dataclasses.replace(self.target, omega=0.0),
                            ('/cmd_vel stale: stopping the wave (omega -> 0)',))

    # -- efficient mode -------------------------------------------------------------
    def _efficient(self, speed: float, yaw_rate: float, now_s: float):
        """(target, saturated, warnings): the map's gait for speed m/s, yaw rate rad/s."""
        if not math.isfinite(yaw_rate):
            raise ValueError(f'non-finite velocity command: speed={speed}, yaw_rate={yaw_rate}')
        ratio = self._desc.surface(self.settings.surface or None).ratio
        lookup = dict(position_limit=self._desc.limits.position,
                      max_omega=self._desc.gait.max_omega)
        found = self._gait_map.lookup(ratio, speed, **lookup)
        gamma, gamma_saturated = self.steering.gamma_for(yaw_rate, found.gait.omega)
        if gamma:
            found = self._gait_map.lookup(ratio, speed, gamma=gamma, **lookup)
        warnings = ()
        if found.ratio_clamped:
            warnings = self._throttled('ratio', f'C_T/C_N = {ratio:g} is outside the gait map, '
                                       'clamped', now_s, RATIO_CLAMPED_REPEAT_S)
        return (dataclasses.replace(found.gait, gamma=gamma),
                found.saturated or gamma_saturated, warnings)

    def _decide(self, target: SerpenoidParams | None, warnings=()) -> Decision:
        if target is not None:
            self.target = target
        return Decision(target, tuple(warnings))

    def _throttled(self, kind: str, text: str, now_s: float, repeat_s: float) -> tuple[str, ...]:
        last = self._last_warning_s.get(kind)
        if last is not None and now_s - last < repeat_s:
            return ()
        self._last_warning_s[kind] = now_s
        return (text,)
