"""Validated settings of the energy monitor node, independent of ROS.

The node declares one ROS parameter per field (defaults and descriptions here),
builds its :class:`~snake_energy.core.energy.RollingEnergyMonitor` from them, and
returns a refused change's ``ValueError`` message as the reason.
"""
from __future__ import annotations

import dataclasses
import math

from snake_description.description import SnakeDescription
from snake_description.parameter_checks import number_in_range, settings_fields

from .energy import RollingEnergyMonitor

# Parameters that can change while the node runs; the others are read-only.
LIVE_PARAMETERS = ('period_s',)

DESCRIPTIONS = {
    'window_s': 's, history the figures average over (a few gait periods)',
    'period_s': 's, gait period; 0 = detect it from the joint angles',
    'publish_rate_hz': 'Hz (wall), figure publication rate',
    'surface': "surface for C_T (tow efficiency), '' = the description's default",
    'c_t': '1/s, tangential friction coefficient overriding the surface, 0 = keep',
    'total_mass': 'kg, robot mass, 0 = from the description',
}


@dataclasses.dataclass(frozen=True)
class MonitorSettings:
    """What each field means: :data:`DESCRIPTIONS` (SI units; 0 = 'from elsewhere')."""
    window_s: float = 10.0
    period_s: float = 0.0
    publish_rate_hz: float = 1.0
    surface: str = ''
    c_t: float = 0.0
    total_mass: float = 0.0

    @classmethod
    def from_mapping(cls, values: dict) -> MonitorSettings:
        """Build and check; raise ValueError naming the offending parameter."""
        settings = cls(**settings_fields(cls, values))
        number_in_range('window_s', settings.window_s, 1e-3, 1e6)
        number_in_range('period_s', settings.period_s, 0.0, 1e6)
        number_in_range('publish_rate_hz', settings.publish_rate_hz, 1e-3, 1e3)
        number_in_range('c_t', settings.c_t, 0.0, math.inf)
        number_in_range('total_mass', settings.total_mass, 0.0, math.inf)
        if not isinstance(settings.surface, str):
            raise ValueError(f'surface must be a surface name, got {settings.surface!r}')
        return settings

    def c_t_of(self, robot: SnakeDescription) -> float:
        """1/s: the override, else the named surface's (DescriptionError if unknown)."""
        return self.c_t or robot.surface(self.surface or None).c_t

    def monitor(self, robot: SnakeDescription) -> RollingEnergyMonitor:
        """The rolling monitor for ``robot`` with these settings."""
        return RollingEnergyMonitor(
            self.window_s, period_s=self.period_s or None,
            total_mass=self.total_mass or robot.total_mass, c_t=self.c_t_of(robot),
            link_length=robot.link.length, gravity=robot.gravity)
