"""The energy monitor's settings (snake_energy.core.monitor_settings), without ROS."""
import math

import pytest

from snake_description.description import DescriptionError, load_description
from snake_energy.core.monitor_settings import DESCRIPTIONS, LIVE_PARAMETERS, MonitorSettings

ROBOT = load_description()


def test_defaults_build_the_monitor_of_the_description():
    settings = MonitorSettings.from_mapping({})
    monitor = settings.monitor(ROBOT)
    assert monitor.window_s == 10.0 and monitor.period_s is None
    assert monitor.total_mass == ROBOT.total_mass
    assert monitor.c_t == ROBOT.surface().c_t
    assert set(DESCRIPTIONS) == set(MonitorSettings.__dataclass_fields__)
    assert set(LIVE_PARAMETERS) <= set(DESCRIPTIONS)


def test_overrides_and_integers_for_floats():
    settings = MonitorSettings.from_mapping({'window_s': 5, 'period_s': 2, 'c_t': 3,
                                             'total_mass': 4, 'surface': 'paper_fig3'})
    assert isinstance(settings.window_s, float) and settings.window_s == 5.0
    monitor = settings.monitor(ROBOT)
    assert (monitor.period_s, monitor.c_t, monitor.total_mass) == (2.0, 3.0, 4.0)
    assert MonitorSettings.from_mapping({'surface': 'paper_fig3'}).c_t_of(ROBOT) == \
        ROBOT.surface('paper_fig3').c_t


@pytest.mark.parametrize('values, named', [
    ({'window_s': -1.0}, 'window_s'), ({'window_s': 0.0}, 'window_s'),
    ({'period_s': -0.5}, 'period_s'), ({'period_s': math.nan}, 'period_s'),
    ({'publish_rate_hz': 0.0}, 'publish_rate_hz'), ({'c_t': math.inf}, 'c_t'),
    ({'total_mass': True}, 'total_mass'), ({'surface': 3}, 'surface'),
    ({'window': 1.0}, 'unknown parameters'),
])
def test_bad_values_are_refused_naming_the_parameter(values, named):
    with pytest.raises(ValueError, match=named):
        MonitorSettings.from_mapping(values)


def test_an_unknown_surface_is_the_descriptions_error():
    with pytest.raises(DescriptionError):
        MonitorSettings.from_mapping({'surface': 'ice'}).monitor(ROBOT)
