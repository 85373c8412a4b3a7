"""The energy study's gait map: surface friction ratio + target speed -> (alpha, beta, omega).

The map file (``snake_gait/config/gait_map.yaml``, written by ``study gait-map``)
holds, for the testbed's number of links and several friction ratios
``C_T/C_N``, the energy-optimal shape (alpha, beta) and the speed that shape
reaches at a few omegas (the calibrated speed-per-omega curve). Lookups
interpolate linearly in ``log(C_T/C_N)`` and in omega, so the result is a
continuous function of ratio and speed; ratios outside the map are clamped to
its ends (the lookup says so), speeds beyond the fastest calibrated point
saturate. ROS-free; units rad, rad/s, m/s.
"""
from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import yaml

from .serpenoid import SerpenoidParams

SCHEMA_VERSION = 1
DEFAULT_MAP_PATH = Path(__file__).resolve().parent.parent / 'config' / 'gait_map.yaml'


class GaitMapError(ValueError):
    """A malformed map file; the message names the file and the key."""


@dataclasses.dataclass(frozen=True)
class MapEntry:
    ratio: float           # C_T/C_N
    alpha: float           # rad
    beta: float            # rad
    omega: tuple           # rad/s, increasing calibration points
    speed: tuple           # m/s at each omega with this shape (net, whole periods)
    power_in: tuple = ()   # W, mean input power at each omega (empty in older maps)


@dataclasses.dataclass(frozen=True)
class MapLookup:
    gait: SerpenoidParams  # alpha, beta, omega (gamma 0)
    saturated: bool        # the speed was beyond the map (omega at its maximum)
    ratio_clamped: bool    # the ratio was outside the map's range


# C_N (1/s) of the study's grounds when a map does not say (maps written before it did).
DEFAULT_MAP_C_N = 10.0


@dataclasses.dataclass(frozen=True)
class GaitMap:
    n_links: int
    entries: tuple         # MapEntry, sorted by ratio
    source: str = '<memory>'
    c_n: float = DEFAULT_MAP_C_N   # 1/s, the grounds' C_N (C_T = ratio * C_N): its powers'

    @classmethod
    def from_mapping(cls, data, source: str = '<memory>') -> GaitMap:
        def fail(message):
            raise GaitMapError(f'{source}: {message}')
        if not isinstance(data, dict) or data.get('schema_version') != SCHEMA_VERSION:
            fail(f'schema_version must be {SCHEMA_VERSION}')
        try:
            n_links = int(data['robot']['n_links'])
            raw = list(data['entries'])
        except (KeyError, TypeError, ValueError) as error:
            fail(f'missing robot.n_links or entries ({error})')
        entries = []
        for index, item in enumerate(raw):
            try:
                entry = MapEntry(float(item['ratio']), float(item['alpha']), float(item['beta']),
                                 tuple(float(w) for w in item['omega']),
                                 tuple(float(v) for v in item['speed']),
                                 tuple(float(p) for p in item.get('power_in', ())))
            except (KeyError, TypeError, ValueError) as error:
                fail(f'entries[{index}]: {error}')
            if entry.power_in and len(entry.power_in) != len(entry.omega):
                fail(f'entries[{index}]: one power_in per omega, or none')
            values = (entry.ratio, entry.alpha, entry.beta) + entry.omega + entry.speed + entry.power_in
            if not all(math.isfinite(v) for v in values) or entry.ratio <= 0:
                fail(f'entries[{index}]: values must be finite and ratio > 0')
            if len(entry.omega) < 1 or len(entry.omega) != len(entry.speed) \
                    or np.any(np.diff(entry.omega) <= 0) or entry.omega[0] <= 0:
                fail(f'entries[{index}]: omega must increase from > 0, one speed per omega')
            entries.append(entry)
        if not entries:
            fail('no entries')
        entries.sort(key=lambda e: e.ratio)
        if any(e.omega != entries[0].omega for e in entries):
            fail('every entry must use the same omega calibration points')
        if len({e.ratio for e in entries}) != len(entries):
            fail('ratios must be distinct')
        c_n = data.get('c_n', DEFAULT_MAP_C_N)
        if isinstance(c_n, bool) or not isinstance(c_n, (int, float)) or not (
                math.isfinite(c_n) and c_n > 0):
            fail(f'c_n must be a number > 0, got {c_n!r}')
        return cls(n_links, tuple(entries), source, float(c_n))

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> GaitMap:
        path = Path(path) if path is not None else DEFAULT_MAP_PATH
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as error:
            raise GaitMapError(f'{path}: cannot read the gait map: {error}') from None
        return cls.from_mapping(data, source=str(path))

    @property
    def ratio_range(self) -> tuple[float, float]:
        return self.entries[0].ratio, self.entries[-1].ratio

    def _weights(self, ratio: float) -> tuple[int, int, float, bool]:
        """(lower index, upper index, weight of the upper one, clamped) in log ratio."""
        if not (math.isfinite(ratio) and ratio > 0):
            raise ValueError(f'friction ratio C_T/C_N must be > 0, got {ratio!r}')
        logs = np.log([e.ratio for e in self.entries])
        x = math.log(ratio)
        clamped = not logs[0] - 1e-12 <= x <= logs[-1] + 1e-12
        x = min(max(x, logs[0]), logs[-1])
        upper = int(np.searchsorted(logs, x, side='left'))
        if upper == 0:
            return 0, 0, 0.0, clamped
        lower = upper - 1
        return lower, upper, float((x - logs[lower]) / (logs[upper] - logs[lower])), clamped

    def shape(self, ratio: float) -> tuple[float, float]:
        """(alpha, beta) rad, the energy-optimal shape on ground of this C_T/C_N."""
        lo, hi, w, _ = self._weights(ratio)
        a, b = self.entries[lo], self.entries[hi]
        return (1 - w) * a.alpha + w * b.alpha, (1 - w) * a.beta + w * b.beta

    def speed_curve(self, ratio: float) -> tuple[np.ndarray, np.ndarray]:
        """(omega rad/s, speed m/s) calibration at this ratio, from (0, 0), speed non-decreasing."""
        lo, hi, w, _ = self._weights(ratio)
        a, b = self.entries[lo], self.entries[hi]
        speed = (1 - w) * np.array(a.speed) + w * np.array(b.speed)
        omega = np.concatenate([[0.0], a.omega])
        # A curve that flattens (servo saturation) is made monotone so that it inverts.
        return omega, np.maximum.accumulate(np.concatenate([[0.0], np.maximum(speed, 0.0)]))

    def predicted_power(self, ratio: float, speed: float, c_n: float | None = None) -> float:
        """W, the study's mean input power of :meth:`lookup`'s gait at this speed (m/s) on
        ground of this C_T/C_N and C_N (1/s; default the map's): the energy per distance
        squared, J = P_in / V^2 (nearly constant along omega), interpolated in omega and
        log ratio, times V^2, scaled by C_N / the map's C_N (viscous friction's power is
        linear in the coefficients at given kinematics, and the speed a gait reaches
        depends on their ratio only, while the links' inertia is small). NaN for a map
        without power figures."""
        found = self.lookup(ratio, speed)
        lo, hi, w, _ = self._weights(ratio)

        def cost(entry):
            if not entry.power_in:
                return math.nan
            per_distance = np.array(entry.power_in) / np.maximum(np.array(entry.speed), 1e-12) ** 2
            return float(np.interp(abs(found.gait.omega), entry.omega, per_distance))
        scale = 1.0 if c_n is None else c_n / self.c_n
        return ((1 - w) * cost(self.entries[lo]) + w * cost(self.entries[hi])) * speed * speed * scale

    def lookup(self, ratio: float, speed: float, *, position_limit: float = math.inf,
               max_omega: float = math.inf, gamma: float = 0.0) -> MapLookup:
        """The gait for a target forward speed (m/s; negative reverses the wave).

        alpha is kept so that 2*alpha + |gamma| stays within ``position_limit``
        (rad) and omega within ``max_omega`` (rad/s).
        """
        if not math.isfinite(speed):
            raise ValueError(f'target speed must be finite, got {speed!r}')
        _, _, _, clamped = self._weights(ratio)
        alpha, beta = self.shape(ratio)
        alpha = max(0.0, min(alpha, 0.5 * (position_limit - abs(gamma))))
        omegas, speeds = self.speed_curve(ratio)
        top = min(float(np.interp(max_omega, omegas, speeds)), float(speeds[-1]))
        wanted = abs(speed)
        saturated = wanted > top + 1e-12
        wanted = min(wanted, top)
        # Invert on the strictly increasing part (plateaus map to their first omega).
        keep = np.concatenate([[True], np.diff(speeds) > 0])
        omega = float(np.interp(wanted, speeds[keep], omegas[keep]))
        omega = min(omega, max_omega)
        return MapLookup(SerpenoidParams(alpha=alpha, beta=beta, gamma=gamma,
                                         omega=math.copysign(omega, speed) if omega else 0.0),
                         saturated, clamped)


def map_document(n_links: int, link_length: float, link_mass: float, entries, *,
                 generated_by: str, notes: str = '', c_n: float = DEFAULT_MAP_C_N) -> dict:
    """The YAML-ready mapping of a map (what :meth:`GaitMap.from_mapping` reads)."""
    return {
        'schema_version': SCHEMA_VERSION,
        'generated_by': generated_by,
        'notes': notes,
        'c_n': c_n,
        'robot': {'n_links': n_links, 'link_length': link_length, 'link_mass': link_mass},
        'entries': [{'ratio': e.ratio, 'alpha': e.alpha, 'beta': e.beta,
                     'omega': list(e.omega), 'speed': list(e.speed),
                     **({'power_in': list(e.power_in)} if e.power_in else {})} for e in entries],
    }
