"""GaitCommander: the gait node's policy, without ROS (the node tests run it across processes)."""
import dataclasses
import math

import pytest

from snake_description.description import load_description
from snake_gait.core import PAPER_EFFICIENT_GAIT
from snake_gait.core.commander import CMD_VEL_IGNORED_REPEAT_S, GaitCommander
from snake_gait.core.gait_map import GaitMap, GaitMapError
from snake_gait.core.settings import GaitSettings

ROBOT = load_description()
GAIT = PAPER_EFFICIENT_GAIT
MANUAL = GaitSettings(shape_mode='alpha_beta_gamma', alpha=GAIT.alpha, beta=GAIT.beta,
                      gamma=0.0, omega=GAIT.omega, a=0.0, b=0.0, c=0.0, rate_hz=50.0,
                      horizon_s=0.2, horizon_points=11, ramp_time_s=1.0, amplitude_rate=0.5,
                      omega_rate=2.0, cmd_vel_timeout_s=0.5, autostart=True)
EFFICIENT = dataclasses.replace(MANUAL, gait_mode='efficient', target_speed=0.03)


def test_manual_command_is_the_linear_calibration_and_goes_stale():
    commander = GaitCommander(ROBOT, MANUAL)
    speed, yaw_rate = 0.04, 0.05
    decision = commander.velocity_command(speed, yaw_rate, now_s=10.0)
    omega = speed / ROBOT.gait.speed_per_omega
    assert decision.target.omega == pytest.approx(omega)
    assert decision.target.gamma == pytest.approx(yaw_rate / (ROBOT.gait.yaw_rate_per_gamma
                                                              * omega))
    assert (decision.target.alpha, decision.target.beta) == (GAIT.alpha, GAIT.beta)
    assert decision.warnings == () and commander.cmd_vel_active
    assert commander.tick(10.0 + MANUAL.cmd_vel_timeout_s).target is None     # still fresh
    stale = commander.tick(10.0 + MANUAL.cmd_vel_timeout_s + 1e-3)
    assert stale.target.omega == 0.0 and stale.target.gamma == decision.target.gamma
    assert stale.warnings == ('/cmd_vel stale: stopping the wave (omega -> 0)',)
    assert not commander.cmd_vel_active and commander.tick(20.0).target is None


def test_a_shape_parameter_takes_control_back_from_the_command():
    commander = GaitCommander(ROBOT, MANUAL)
    commander.velocity_command(0.02, 0.0, now_s=1.0)
    changed = dataclasses.replace(MANUAL, alpha=0.5)
    decision = commander.apply_settings(changed, {'alpha'}, now_s=1.1)
    assert decision.target.alpha == 0.5 and decision.target.omega == MANUAL.omega
    assert not commander.cmd_vel_active
    # A parameter that does not choose the gait leaves the target alone.
    assert commander.apply_settings(changed, {'rate_hz'}, now_s=1.2).target is None


def test_saturation_is_warned_once_per_episode_and_bad_commands_at_most_once_a_second():
    commander = GaitCommander(ROBOT, MANUAL)
    too_fast = 10 * ROBOT.gait.speed_per_omega * ROBOT.gait.max_omega
    first = commander.velocity_command(too_fast, 0.0, now_s=0.0)
    assert first.target.omega == ROBOT.gait.max_omega and len(first.warnings) == 1
    assert commander.velocity_command(too_fast, 0.0, now_s=0.1).warnings == ()
    assert commander.cmd_vel_saturated
    warned = [commander.velocity_command(math.nan, 0.0, now_s=1.0 + 0.1 * k).warnings
              for k in range(int(2 * CMD_VEL_IGNORED_REPEAT_S / 0.1) + 1)]
    assert sum(len(w) for w in warned) == 3          # at 1.0 s, 2.0 s and 3.0 s
    assert all(not w or w[0].startswith('/cmd_vel ignored: non-finite') for w in warned)
    assert commander.target.omega == ROBOT.gait.max_omega   # an ignored command changes nothing


def test_efficient_mode_follows_the_map_and_turns_with_the_manual_formula():
    commander = GaitCommander(ROBOT, EFFICIENT)
    gait_map = GaitMap.load()
    ratio = ROBOT.surface().ratio
    start = commander.start(now_s=0.0).target
    expected = gait_map.lookup(ratio, EFFICIENT.target_speed,
                               position_limit=ROBOT.limits.position,
                               max_omega=ROBOT.gait.max_omega).gait
    assert start == expected
    turning = commander.velocity_command(0.05, 0.1, now_s=1.0).target
    gamma, _ = commander.steering.gamma_for(0.1, turning.omega)
    assert turning.gamma == pytest.approx(gamma) and gamma != 0.0
    stale = commander.tick(1.0 + EFFICIENT.cmd_vel_timeout_s + 1e-3)
    assert stale.target == expected and stale.warnings[0].startswith(
        '/cmd_vel stale: back to target_speed 0.03 m/s')


def test_an_unloadable_map_or_unknown_surface_is_refused_with_a_reason():
    def broken():
        raise GaitMapError('gait map: no such file')
    with pytest.raises(ValueError, match='no such file'):
        GaitCommander(ROBOT, EFFICIENT, load_gait_map=broken)
    commander = GaitCommander(ROBOT, MANUAL, load_gait_map=broken)   # manual needs no map
    with pytest.raises(ValueError, match='surface'):
        commander.check(dataclasses.replace(MANUAL, surface='lava'))


def test_efficient_mode_follows_a_good_ground_estimate_with_hysteresis_and_timeout():
    """Issue 13: the gait for the estimated C_T/C_N (the map's shape there) once a good
    estimate comes; small moves of the estimate keep the gait, a stale one gives it back
    to the surface, poor or uncertain fits are ignored with a (throttled) warning."""
    gait_map = GaitMap.load()
    commander = GaitCommander(ROBOT, EFFICIENT)
    start = commander.start(0.0).target
    surface_ratio = ROBOT.surface(EFFICIENT.surface or None).ratio
    assert commander.ground.source.startswith('surface') and commander.ground.ratio == surface_ratio
    low = ROBOT.surface('low_ratio')                                  # C_T/C_N = 0.01
    decision = commander.ground_estimate(low.c_t, low.c_n, 0.02, 0.02, 0.99, now_s=1.0)
    expected = gait_map.lookup(low.ratio, EFFICIENT.target_speed,
                               position_limit=ROBOT.limits.position,
                               max_omega=ROBOT.gait.max_omega).gait
    assert (decision.target.alpha, decision.target.beta, decision.target.omega) == pytest.approx(
        (expected.alpha, expected.beta, expected.omega))
    assert (decision.target.alpha, decision.target.beta) != pytest.approx((start.alpha, start.beta))
    assert commander.ground.source == 'terrain_estimator'
    assert commander.ground.ratio == pytest.approx(low.ratio)
    assert decision.notes and 'terrain_estimator' in decision.notes[0]
    # Within the hysteresis band: the gait stays; beyond it: re-targeted.
    assert commander.ground_estimate(low.c_t * 1.1, low.c_n, 0.02, 0.02, 0.99, 2.0).target is None
    moved = commander.ground_estimate(low.c_t * 2.0, low.c_n, 0.02, 0.02, 0.99, 3.0)
    assert moved.target is not None and commander.ground.ratio == pytest.approx(2 * low.ratio)
    # Poor or uncertain estimates are ignored, warned about once per 10 s.
    poor = commander.ground_estimate(1.0, 1.0, 0.02, 0.02, 0.5, 4.0)
    assert poor.target is None and 'poor fit' in poor.warnings[0]
    assert commander.ground_estimate(1.0, 1.0, 0.5, 0.5, 0.99, 5.0).warnings == ()
    assert 'uncertain' in commander.ground_estimate(1.0, 1.0, 0.5, 0.5, 0.99, 15.0).warnings[0]
    assert commander.ground_estimate(math.nan, 1.0, 0.0, 0.0, 1.0, 30.0).target is None
    # The estimate goes stale: back to the surface's ratio and the start's gait.
    assert commander.tick(3.0 + EFFICIENT.terrain_timeout_s).target is None
    stale = commander.tick(3.0 + EFFICIENT.terrain_timeout_s + 0.1)
    assert stale.target == start and commander.ground.ratio == surface_ratio
    # follow_terrain off: estimates are kept for the record but do not move the gait.
    fixed = GaitCommander(ROBOT, dataclasses.replace(EFFICIENT, follow_terrain=False))
    fixed.start(0.0)
    assert fixed.ground_estimate(low.c_t, low.c_n, 0.02, 0.02, 0.99, 1.0).target is None
    assert fixed.ground.ratio == surface_ratio


@pytest.mark.parametrize('name, value', [('terrain_timeout_s', 0.0), ('terrain_timeout_s', math.nan),
                                         ('terrain_hysteresis', -0.1), ('follow_terrain', 1)])
def test_terrain_settings_are_checked(name, value):
    values = dataclasses.asdict(dataclasses.replace(EFFICIENT, **{name: value}))
    with pytest.raises(ValueError, match=name):
        GaitSettings.from_mapping(values, n_links=ROBOT.n_links,
                                  position_limit=ROBOT.limits.position,
                                  max_omega=ROBOT.gait.max_omega)
