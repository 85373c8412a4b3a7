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
  (manual) or goes back to ``target_speed`` (efficient); a ground estimate older than
  ``terrain_timeout_s`` stops counting;
- a ground estimate (the terrain estimator's C_T, C_N, their relative standard
  deviations and the fit's R^2): with ``follow_terrain``, efficient mode chooses its
  gait for the estimated C_T/C_N instead of the surface's, once the estimate is good
  (R^2 >= :data:`MIN_R_SQUARED`, ratio uncertainty <= :data:`MAX_RATIO_RELATIVE_STD`)
  and has moved by more than ``terrain_hysteresis`` (relative) from the ratio the gait
  was chosen for. The generator's slew limits carry the gait over.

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
EFFICIENT_PARAMETERS = frozenset({'gait_mode', 'target_speed', 'surface', 'follow_terrain'})
# s between repeats of one kind of warning (a publisher of bad commands repeats at its rate).
CMD_VEL_IGNORED_REPEAT_S = 1.0
RATIO_CLAMPED_REPEAT_S = 10.0
TERRAIN_IGNORED_REPEAT_S = 10.0
# A ground estimate is followed only when its fit explains this share of the torque
# variance (the terrain estimator's own 'poor fit' bound) and the ratio C_T/C_N is known
# to this relative standard deviation (sqrt of the sum of the two squared).
MIN_R_SQUARED = 0.9
MAX_RATIO_RELATIVE_STD = 0.25


@dataclasses.dataclass(frozen=True)
class Ground:
    """The C_T/C_N the efficient gait is chosen for, and where it came from."""
    ratio: float
    source: str            # 'surface <name>' or 'terrain_estimator'
    stamp_s: float = math.nan   # s, node clock, of the estimate (surface: NaN)


@dataclasses.dataclass(frozen=True)
class Decision:
    target: SerpenoidParams | None = None     # the generator's new target; None: keep
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()               # what changed and why, for the log (info)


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
        self.estimate: Ground | None = None        # the last good ground estimate
        self.ground: Ground = self._surface_ground()   # what the efficient gait is for
        self._command = (settings.target_speed, 0.0)   # m/s, rad/s the efficient gait is for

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

    def ground_estimate(self, c_t: float, c_n: float, c_t_relative_std: float,
                        c_n_relative_std: float, r_squared: float, now_s: float) -> Decision:
        """The terrain estimator's estimate: C_T, C_N (1/s), their relative standard
        deviations and the fit's R^2 (see the module doc)."""
        values = (c_t, c_n, c_t_relative_std, c_n_relative_std, r_squared)
        if not all(math.isfinite(v) for v in values) or c_t <= 0 or c_n <= 0:
            reason = f'not a ground estimate: {values}'
        elif r_squared < MIN_R_SQUARED:
            reason = f'poor fit (R^2 {r_squared:.3f} < {MIN_R_SQUARED})'
        elif math.hypot(c_t_relative_std, c_n_relative_std) > MAX_RATIO_RELATIVE_STD:
            reason = (f'C_T/C_N uncertain (relative std '
                      f'{math.hypot(c_t_relative_std, c_n_relative_std):.2f} > '
                      f'{MAX_RATIO_RELATIVE_STD})')
        else:
            reason = None
        if reason is not None:
            return Decision(warnings=self._throttled(
                'terrain', f'ground estimate ignored: {reason}', now_s, TERRAIN_IGNORED_REPEAT_S))
        self.estimate = Ground(c_t / c_n, 'terrain_estimator', now_s)
        return self._follow_ground(now_s)

    def tick(self, now_s: float) -> Decision:
        """Time passes: a stale command gives the gait back to the parameters; a stale
        ground estimate gives efficient mode back to the surface's ratio."""
        if self.ground.source == 'terrain_estimator' and \
                now_s - self.ground.stamp_s > self.settings.terrain_timeout_s:
            decision = self._follow_ground(now_s)
            if decision.target is not None or decision.notes:
                return decision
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
    def _surface_ground(self) -> Ground:
        surface = self._desc.surface(self.settings.surface or None)
        return Ground(surface.ratio, f'surface {surface.name}')

    def _ground_now(self, now_s: float) -> Ground:
        """The estimate while it is fresh and followed, else the surface's ratio."""
        estimate = self.estimate
        if self.settings.follow_terrain and estimate is not None and \
                now_s - estimate.stamp_s <= self.settings.terrain_timeout_s:
            return estimate
        return self._surface_ground()

    def _follow_ground(self, now_s: float) -> Decision:
        """Re-target efficient mode when the ground it is for has changed enough."""
        ground = self._ground_now(now_s)
        moved = abs(math.log(ground.ratio / self.ground.ratio)) > \
            math.log1p(self.settings.terrain_hysteresis)
        if ground.source == self.ground.source and not moved:
            self.ground = dataclasses.replace(self.ground, stamp_s=ground.stamp_s)   # fresh
            return Decision()
        note = (f'ground: C_T/C_N {ground.ratio:.3g} from {ground.source} '
                f'(was {self.ground.ratio:.3g} from {self.ground.source})')
        if self.settings.gait_mode != 'efficient':
            self.ground = ground
            return Decision(notes=(note,))
        target, _, warnings = self._efficient(*self._command, now_s)
        decision = self._decide(target, warnings)
        return dataclasses.replace(decision, notes=(note,))

    def _efficient(self, speed: float, yaw_rate: float, now_s: float):
        """(target, saturated, warnings): the map's gait for speed m/s, yaw rate rad/s."""
        if not math.isfinite(yaw_rate):
            raise ValueError(f'non-finite velocity command: speed={speed}, yaw_rate={yaw_rate}')
        self.ground = self._ground_now(now_s)
        self._command = (speed, yaw_rate)
        ratio = self.ground.ratio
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
