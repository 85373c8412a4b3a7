"""The gait map: loading, continuity of the interpolation, limits, and the shipped data file."""
import math

import numpy as np
import pytest

from snake_description.description import load_description
from snake_gait.core.gait_map import DEFAULT_MAP_PATH, GaitMap, GaitMapError, MapEntry, map_document

OMEGAS = (0.5, 1.0, 2.0, 4.0)


def small_map():
    entries = [MapEntry(0.01, 0.3, 0.9, OMEGAS, (0.02, 0.04, 0.08, 0.15)),
               MapEntry(0.1, 0.4, 0.8, OMEGAS, (0.01, 0.02, 0.04, 0.07)),
               MapEntry(0.5, 0.7, 0.6, OMEGAS, (0.003, 0.006, 0.011, 0.02))]
    return GaitMap.from_mapping(map_document(9, 0.1, 0.4, entries, generated_by='test'))


def test_entries_are_reproduced_exactly():
    gait_map = small_map()
    found = gait_map.lookup(0.1, 0.04)
    assert (found.gait.alpha, found.gait.beta) == pytest.approx((0.4, 0.8))
    assert found.gait.omega == pytest.approx(2.0)
    assert not found.saturated and not found.ratio_clamped


def test_interpolation_is_continuous_in_ratio_and_speed():
    gait_map = small_map()
    ratios = np.geomspace(0.005, 1.0, 400)
    speeds = np.linspace(-0.1, 0.1, 401)
    for speed in (0.01, 0.05):
        values = np.array([[g.alpha, g.beta, g.omega] for g in
                           (gait_map.lookup(r, speed).gait for r in ratios)])
        assert np.max(np.abs(np.diff(values, axis=0))) < 0.05
    omegas = np.array([gait_map.lookup(0.07, v).gait.omega for v in speeds])
    assert np.max(np.abs(np.diff(omegas))) < 0.1
    assert np.all(np.diff(omegas) >= -1e-12)          # more speed never means less omega
    assert gait_map.lookup(0.07, 0.0).gait.omega == 0.0


def test_limits_saturation_and_clamping():
    gait_map = small_map()
    desc = load_description()
    found = gait_map.lookup(0.5, 1.0, position_limit=1.2, max_omega=3.0, gamma=0.2)
    assert found.saturated
    assert 2 * found.gait.alpha + abs(found.gait.gamma) <= 1.2 + 1e-12
    assert found.gait.omega == pytest.approx(3.0)
    assert gait_map.lookup(2.0, 0.01).ratio_clamped
    assert gait_map.lookup(0.1, -0.04).gait.omega == pytest.approx(-2.0)
    for ratio in np.geomspace(1e-3, 1.0, 50):
        for speed in np.linspace(0, 0.3, 31):
            g = gait_map.lookup(ratio, speed, position_limit=desc.limits.position,
                                max_omega=desc.gait.max_omega).gait
            assert 0 <= 2 * g.alpha <= desc.limits.position and 0 <= g.omega <= desc.gait.max_omega


@pytest.mark.parametrize('change', [
    {'schema_version': 7}, {'entries': []},
    {'entries': [{'ratio': 0.1, 'alpha': 0.3, 'beta': 0.8, 'omega': [2, 1], 'speed': [0.1, 0.2]}]},
    {'entries': [{'ratio': -1, 'alpha': 0.3, 'beta': 0.8, 'omega': [1], 'speed': [0.1]}]},
])
def test_bad_maps_are_rejected(change):
    document = {**map_document(9, 0.1, 0.4, small_map().entries, generated_by='test'), **change}
    with pytest.raises(GaitMapError):
        GaitMap.from_mapping(document)


def test_shipped_map_loads_and_covers_the_description_surfaces():
    gait_map = GaitMap.load(DEFAULT_MAP_PATH)
    desc = load_description()
    assert gait_map.n_links == desc.n_links
    for name, surface in desc.surfaces.items():
        if surface.ratio >= 1.0:
            continue        # isotropic ground: no propulsion, nothing to map
        found = gait_map.lookup(surface.ratio, 0.03, position_limit=desc.limits.position,
                                max_omega=desc.gait.max_omega)
        assert math.isfinite(found.gait.omega) and found.gait.omega > 0, name
