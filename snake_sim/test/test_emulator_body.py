"""The emulator's dynamics body (hardware-in-the-loop): the modules move as the simulated snake.

The bridge core and the emulator run back to back on python-can's virtual bus
(LoopbackRig), in lock step on a simulated clock: each control cycle moves the
clock on by one period and the emulator answers its SYNC before the next, so the
physics and the firmware's watchdog are the same on any machine load.
A standalone SnakeStepper fed the setpoints read off the bus (decoded with
cantools from the DBC, not by the code under test) is the independent record.
"""
from __future__ import annotations

import time

import can
import cantools
import numpy as np
import pytest

from snake_description.description import DescriptionError, load_description
from snake_gait.core import PAPER_EFFICIENT_GAIT, GaitGenerator, serpenoid
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.bridge import BridgeSettings
from snake_hw_bridge.core.emulator import EmulatorCore, FaultInjection, make_body
from snake_hw_bridge.core.loopback import LoopbackRig, SimulatedClock, virtual_config
from snake_hw_bridge.core.servo_model import INTERPOLATION_HORIZON_S, Drive, ServoParams
from snake_sim.core import SnakeStepper
from snake_sim.emulator_body import DynamicsBody

DESCRIPTION = load_description()
N_JOINTS = DESCRIPTION.n_joints
SERVO_NODES = DESCRIPTION.can.node_ids[:N_JOINTS]
DB = cantools.database.load_file(str(proto.DBC_PATH))
PHYSICS_RATE_HZ = 1000.0
DT = 1.0 / PHYSICS_RATE_HZ
# Feedback frames round to the DBC's resolution (rad, rad/s, N*m): half a step.
FEEDBACK_RESOLUTION = {'POSITION': 1e-4, 'VELOCITY': 1e-3, 'TORQUE': 1e-3}
# One trajectory for the whole run (the gait node would stream): no command timeout.
STREAMED = BridgeSettings(feedback_timeout_cycles=100, status_timeout_s=2.0, command_timeout_s=10.0,
                          disable_timeout_s=20.0)
WAIT_S = 3.0
# Joint position error of these servos (kp 20 N*m/rad, kd 0.5 N*m*s/rad) on the paper's
# gait (+-1.4 rad, +-4.2 rad/s): 0.011 rad at most measured on the simulated body, 0.009
# rad on the servo body's fixed load; the bound leaves room for neither to change much.
TRACKING_ERROR_RAD = 0.02




def dynamics_body() -> DynamicsBody:
    return make_body('dynamics', DESCRIPTION, physics_rate_hz=PHYSICS_RATE_HZ)


def paper_gait(duration_s: float, points_per_s: int = 100):
    """(times s, q rad, dq rad/s): the paper's efficient gait from straight, ramped in 0.5 s."""
    gait = GaitGenerator(N_JOINTS, PAPER_EFFICIENT_GAIT, position_limit=DESCRIPTION.limits.position,
                         amplitude_rate=1.0, omega_rate=1.0, ramp_time=0.5)
    gait.enable(True)
    times = np.arange(int(duration_s * points_per_s) + 1) / points_per_s
    samples = []
    for _ in times:
        samples.append(gait.sample([0.0]))
        gait.step(1.0 / points_per_s)
    return times, [s.q[0] for s in samples], [s.dq[0] for s in samples]


class Lockstep:
    """A LoopbackRig on a simulated clock; :meth:`cycle` runs one control period."""

    def __init__(self, rig: LoopbackRig, clock: SimulatedClock):
        self.rig, self.clock = rig, clock

    def cycle(self) -> None:
        self.clock.now += self.rig.period_s
        self.rig.cycle(self.clock.now)    # lock step: the emulator has answered
        assert self.rig.emulator.last_sync == self.rig.bridge.last_sync


@pytest.fixture
def lockstep():
    clock = SimulatedClock()
    rig = LoopbackRig(virtual_config(), DESCRIPTION, STREAMED, clock=clock, body=dynamics_body())
    yield Lockstep(rig, clock)
    rig.close()


def monitored_with_answers(rig, timeout_s: float = WAIT_S) -> list:
    """The monitor's frames up to the last SYNC, and on until every servo module's
    FEEDBACK answering that SYNC is in (answers may trail the next SYNC's frames)."""
    frames = rig.monitored()
    waiting = {proto.feedback_id(n) for n in SERVO_NODES}
    deadline = time.monotonic() + timeout_s
    while waiting and time.monotonic() < deadline:
        frame = rig.monitor.get_message(timeout=0.05)
        if frame is not None:
            frames.append(frame)
            if frame.arbitration_id in waiting and DB.decode_message(
                    frame.arbitration_id, frame.data)['SYNC_ECHO'] == rig.bridge.last_sync:
                waiting.discard(frame.arbitration_id)
    return frames


def bus_record(frames):
    """Per SYNC on the bus, in order: (setpoints (q, dq) or None, {node: FEEDBACK signals})."""
    syncs, setpoints, by_counter = [], {}, {}
    for frame in frames:
        if frame.is_error_frame:
            continue
        name = DB.get_message_by_frame_id(frame.arbitration_id).name
        signals = DB.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
        if name.startswith('SETPOINT_'):
            setpoints.update(signals)
        elif name == 'SYNC':
            sent = None
            if setpoints:
                sent = tuple(np.array([setpoints[f'JOINT_{j}_{kind}'] for j in range(1, N_JOINTS + 1)])
                             for kind in ('POSITION', 'VELOCITY'))
            syncs.append((sent, {}))
            by_counter[signals['SYNC_COUNTER']] = syncs[-1][1]   # a FEEDBACK answers the latest
            setpoints = {}
        elif name.startswith('FEEDBACK_') and signals['SYNC_ECHO'] in by_counter:
            by_counter[signals['SYNC_ECHO']][int(name.split('_')[1])] = signals
    return syncs


def replay(syncs, steps_per_cycle: int):
    """A standalone SnakeStepper fed the same setpoints the way the firmware applies them
    (docs/hardware_bridge.md): from each SYNC on, the position setpoint moves on with the
    velocity setpoint for at most INTERPOLATION_HORIZON_S. Per SYNC: (joint positions when
    the SYNC arrived, velocities and efforts averaged over the steps since the previous
    one, reference (rad) at the last step before it)."""
    stepper = SnakeStepper(DESCRIPTION, DESCRIPTION.surface(None), dt=DT)
    # The body held the straight pose (zero reference) before the recorded cycles; each
    # step starts from the previous step's reference, so the replay starts from it too.
    stepper.reset(reference=(np.zeros(N_JOINTS), np.zeros(N_JOINTS)))
    q_set, dq_set, age = np.zeros(N_JOINTS), np.zeros(N_JOINTS), 0.0
    reference = np.zeros(N_JOINTS)
    out = []
    for k, (sent, _) in enumerate(syncs):
        for _ in range(steps_per_cycle if k else 0):
            age += DT
            reference = q_set + dq_set * min(age, INTERPOLATION_HORIZON_S)
            stepper.step(reference, dq_set if age <= INTERPOLATION_HORIZON_S else np.zeros(N_JOINTS))
        # FEEDBACK: the position at the SYNC, velocity and torque over the cycle before it
        velocities, efforts = stepper.interval_means.take()
        out.append((stepper.state.joint_positions, velocities, efforts, reference))
        if sent is not None:
            (q_set, dq_set), age = sent, 0.0
    return out


def feedback_array(syncs, signal: str) -> np.ndarray:
    return np.array([[feedback[n][signal] for n in SERVO_NODES] for _, feedback in syncs])


def test_paper_gait_through_the_bridge_moves_the_modules_as_the_simulated_snake(lockstep):
    rig, body = lockstep.rig, lockstep.rig.emulator.servos
    while any(m.stale for m in rig.bridge.modules):
        lockstep.cycle()
    rig.bridge.set_trajectory(DESCRIPTION.joint_names, *paper_gait(3.0), lockstep.clock.now,
                              lockstep.clock.now)
    rig.monitored()
    steps_before = body.steps
    cycles = 500                 # 2.5 s: the ramp and 0.95 gait periods (omega 3 rad/s)
    for _ in range(cycles):
        lockstep.cycle()          # the first takes the ENABLE before its setpoints
    assert all(s is proto.ModuleState.ENABLED for s in rig.emulator.states.values())
    syncs = bus_record(monitored_with_answers(rig))
    assert len(syncs) == cycles and all(len(f) == N_JOINTS for _, f in syncs)
    steps_per_cycle = round(rig.period_s / DT)
    assert body.steps - steps_before == cycles * steps_per_cycle     # the fixed physics rate

    # The same setpoints into a standalone stepper give the same joints, to the
    # resolution of the FEEDBACK signals (the setpoints it gets are the quantised ones).
    expected = replay(syncs, steps_per_cycle)
    for index, signal in enumerate(('POSITION', 'VELOCITY', 'TORQUE')):
        error = np.abs(feedback_array(syncs, signal) - np.array([e[index] for e in expected]))
        assert error.max() <= FEEDBACK_RESOLUTION[signal] / 2 + 1e-9, (signal, error.max())
    # So the efforts are the stepper's joint torques (the body's load, not a fixed
    # inertia's), and the body crawled forward.
    assert np.abs(feedback_array(syncs, 'TORQUE')).max() > 0.5
    assert body.stepper.state.com_position[0] - DESCRIPTION.body_length / 2 > 0.02   # m, forward

    # Tracking: each FEEDBACK against the reference the servo tracked at that instant,
    # once the ramp (0.5 s) and its transient are over (0.75 s = 150 cycles).
    reference = np.array([e[3] for e in expected])
    tracking = np.abs(feedback_array(syncs, 'POSITION') - reference)[150:]
    assert tracking.max() < TRACKING_ERROR_RAD, tracking.max()
    assert np.ptp(reference[150:], axis=0).min() > 2.0       # the gait was running


def test_firmware_watchdog_stops_the_dynamics_body_in_time_and_it_holds_its_pose(lockstep):
    rig, clock = lockstep.rig, lockstep.clock
    emulator, body = rig.emulator, rig.emulator.servos
    while any(m.stale for m in rig.bridge.modules):
        lockstep.cycle()
    rig.bridge.set_trajectory(DESCRIPTION.joint_names, *paper_gait(3.0), clock.now, clock.now)
    for _ in range(round(0.7 / rig.period_s)):      # past the ramp: the body is moving
        lockstep.cycle()
    assert all(s is proto.ModuleState.ENABLED for s in emulator.states.values())
    assert np.abs(body.dq).max() > 0.3
    # The host dies without a safe stop: no heartbeat, no more setpoints; the firmware's
    # timer ticks on at its period.
    ticks = [clock.now]
    while not all(s is proto.ModuleState.WATCHDOG_STOP for s in emulator.states.values()):
        assert clock.now - ticks[0] < 2.0, 'the watchdog did not stop the modules'
        clock.now += proto.EMULATOR_TICK_PERIOD_S
        emulator.tick()
        ticks.append(clock.now)
    # proto.WATCHDOG_STOP_BOUND_S is heartbeat age + timeout + one tick: stopped at the
    # first tick past the firmware's timeout after the last heartbeat heard, not later.
    heard = emulator.last_heartbeat_s
    assert clock.now - heard <= proto.WATCHDOG_STOP_BOUND_S
    assert ticks[-1] - heard > proto.FIRMWARE_WATCHDOG_TIMEOUT_S >= ticks[-2] - heard, \
        (ticks[-2:], heard)
    # Stopped modules hold where they stopped (not straight, not limp).
    held = body.hold_q.copy()
    assert np.abs(held).max() > 0.1
    for _ in range(round(0.5 / proto.EMULATOR_TICK_PERIOD_S)):
        clock.now += proto.EMULATOR_TICK_PERIOD_S
        emulator.tick()
    np.testing.assert_allclose(body.q, held, atol=0.03)
    assert np.abs(body.dq).max() < 0.1


# -- the emulator's firmware with the dynamics body, on a hand-driven clock -----------------
@pytest.fixture
def emulator():
    clock = SimulatedClock()
    core = EmulatorCore.open(virtual_config(), DESCRIPTION, clock=clock, body=dynamics_body(),
                             threaded=False)
    yield core, clock
    core.close()


def run_gait(core, clock, duration_s: float, start_s: float = 0.0) -> np.ndarray:
    """Feed the paper's gait at 200 Hz (heartbeat, setpoints, SYNC); joint positions per cycle."""
    p, period = core.protocol, 0.005
    history = []
    for k in range(round(duration_s / period)):
        clock.now += period
        q, dq, _ = serpenoid(start_s + (k + 1) * period, PAPER_EFFICIENT_GAIT, N_JOINTS)
        for frame in [p.heartbeat_frame(proto.HostState.ENABLED), *p.setpoint_frames(q, dq),
                      p.sync_frame(k)]:
            core.on_message(frame)
        history.append(np.array(core.servos.q))
    return np.array(history)


def test_a_faulted_module_holds_while_the_others_drive_and_an_estop_holds_them_all(emulator):
    core, clock = emulator
    body = core.servos
    core.on_message(core.protocol.heartbeat_frame(proto.HostState.ENABLED))
    core.on_message(core.protocol.enable_frame(True))
    run_gait(core, clock, 0.5)
    core.set_faults(FaultInjection(faulted=frozenset({SERVO_NODES[2]})))
    assert body.drive[2] == Drive.LIMP and body.hold_q[2] == body.q[2]
    held = body.hold_q[2]
    history = run_gait(core, clock, 1.0, start_s=0.5)
    assert np.abs(history[:, 2] - held).max() < 0.05        # pushed by its neighbours only
    assert np.ptp(history[:, [1, 3]], axis=0).min() > 0.5   # they kept going
    core.on_message(core.protocol.estop_frame())
    assert set(core.states.values()) == {proto.ModuleState.ESTOP, proto.ModuleState.FAULT}
    held = body.hold_q.copy()
    for _ in range(100):                  # 0.5 s with no new setpoints
        clock.now += 0.005
        core.tick()
    np.testing.assert_allclose(body.q, held, atol=0.05)
    assert np.abs(body.dq).max() < 0.05


def feedback_of_synced_gait(gait, period_s: float, cycles: int, late_s: float,
                            tick_between: bool = False):
    """The emulator with the dynamics body on a hand-driven clock (its frames' wall clock
    too), fed ``gait`` in ``cycles`` SYNC cycles of ``period_s``, each SYNC handled
    ``late_s`` after its bus time (with a tick halfway if ``tick_between``). Returns
    (bus times s from the start (C,), and positions rad, velocities rad/s, torques N*m
    (C, n_joints) from the FEEDBACK frames as the bridge decodes them)."""
    clock = SimulatedClock()
    core = EmulatorCore.open(virtual_config(), DESCRIPTION, clock=clock, wall_clock=clock,
                             body=dynamics_body(), threaded=False)
    sent = []
    core._send = sent.append
    p = core.protocol
    try:
        core.on_message(p.heartbeat_frame(proto.HostState.ENABLED))
        core.on_message(p.enable_frame(True))
        start, bus_times = clock.now, []
        for k in range(cycles):
            bus_time = start + (k + 1) * period_s
            clock.now = bus_time
            q, dq, _ = serpenoid((k + 1) * period_s, gait, N_JOINTS)
            for frame in (p.heartbeat_frame(proto.HostState.ENABLED), *p.setpoint_frames(q, dq)):
                core.on_message(frame)
            sync = p.sync_frame(k % 256)
            sync.timestamp = bus_time
            bus_times.append(bus_time - start)
            if tick_between:
                clock.now = bus_time + late_s / 2
                core.tick()
            clock.now = bus_time + late_s
            core.on_message(sync)
    finally:
        core.close()
    feedback = [r for r in map(p.decode, sent) if isinstance(r, proto.Feedback)]
    return (np.array(bus_times), *(
        np.array([[getattr(r, name) for r in feedback if r.node_id == node]
                  for node in SERVO_NODES]).T for name in ('position', 'velocity', 'torque')))


def test_feedback_is_the_body_at_the_syncs_instant_between_physics_steps():
    """Issue 13 (the terrain chain through the bridge): each FEEDBACK is the body at its
    SYNC's bus time, not at the last whole physics step nor at the (late) handling, and
    its means cover the interval between the two SYNC instants, so the displacement
    between two FEEDBACKs is their interval's mean velocity times its length. SYNCs
    every 5.3 ms (not whole 1 ms steps), each handled 2.5 ms after its bus time, a tick
    in between. Measured: 0.35 % of the joint speeds RMS (8.6 % when FEEDBACK was the
    body at the handling's last whole step)."""
    t, q, v, _ = feedback_of_synced_gait(PAPER_EFFICIENT_GAIT, 0.0053, 400, 0.0025,
                                         tick_between=True)
    q, v = q[:, 3], v[:, 3]
    moved = (q[101:] - q[100:-1]) / np.diff(t[100:])
    mismatch = np.sqrt(np.mean((moved - v[101:]) ** 2)) / np.sqrt(np.mean(v[101:] ** 2))
    print(f'displacement / interval vs the interval mean velocity: {100 * mismatch:.2f} % RMS')
    assert mismatch < 0.01


@pytest.mark.slow
def test_the_ground_is_found_through_the_modules_feedback():
    """Issue 13, the terrain chain through the CAN protocol: the paper's shape at 0.05
    m/s on paper_efficient, SYNC at 200 Hz in lock step (each handled 1 ms late), the
    FEEDBACK frames as the bridge decodes them (positions quantized to 1e-4 rad,
    velocities to 1e-3 rad/s), and the friction estimator on the last 8 s. Measured:
    C_T 1.0024, C_N 9.983 (true 1, 10), R^2 0.998; before the estimator integrated the
    mean velocities and the emulator sampled at the SYNC's instant, R^2 -0.7 (the
    quantized positions differentiated twice)."""
    from snake_gait.core import SerpenoidParams
    from snake_sim.core.model import SnakeModel
    from snake_sim.core.terrain import estimate_viscous_friction
    t, q, dq, tau = feedback_of_synced_gait(SerpenoidParams(0.7, 0.8, 0.0, 1.856), 0.005,
                                            2400, 0.001)
    window = t > t[-1] - 8.0
    found = estimate_viscous_friction(SnakeModel.from_description(DESCRIPTION), t[window],
                                      q[window], dq[window], tau[window])
    print(f'through FEEDBACK: C_T {found.c_t:.4f}, C_N {found.c_n:.4f} (true 1, 10), '
          f'R^2 {found.r_squared:.4f}')
    assert found.r_squared > 0.99
    assert found.c_t == pytest.approx(1.0, rel=0.02) and found.c_n == pytest.approx(10.0, rel=0.02)


def test_dynamics_body_steps_at_its_fixed_rate_and_reports_the_stepper_state():
    body = dynamics_body()
    body.set_drive(slice(None), Drive.ACTIVE)
    body.set_reference(slice(None), 0.3, 0.0)
    for _ in range(5):
        body.advance(0.4 * DT)           # 2 ms: two whole steps, the rest carried
    assert body.steps == 2
    body.advance(0.0)
    for _ in range(998):
        body.advance(DT)
    assert body.steps == 1000
    state = body.stepper.state
    assert state.t == pytest.approx(1.0)
    assert np.array_equal(body.q, state.joint_positions) and np.array_equal(body.dq,
                                                                           state.joint_velocities)
    np.testing.assert_allclose(body.q, 0.3, atol=5e-3)      # it settled on the reference


@pytest.mark.parametrize('kwargs, error, match', [
    ({'model': 'rigid'}, ValueError, 'body_model must be one of servo, dynamics'),
    ({'model': 'dynamics', 'surface': 'ice'}, DescriptionError, 'ice'),
    ({'model': 'dynamics', 'physics_rate_hz': 50.0}, ValueError, 'physics_rate_hz'),
], ids=['model', 'surface', 'rate'])
def test_bad_body_configuration_is_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        make_body(description=DESCRIPTION, **kwargs)


@pytest.mark.parametrize('options, match', [
    ({'body': make_body('servo', DESCRIPTION.with_overrides(n_links=4))}, 'the body has 3 joints'),
    ({'body': make_body('servo', DESCRIPTION), 'servo': ServoParams.from_description(DESCRIPTION)},
     'give servo or body'),
], ids=['joints', 'both'])
def test_emulator_refuses_a_body_that_does_not_fit(options, match):
    bus = can.Bus(interface='virtual', channel=virtual_config().channel)
    try:
        with pytest.raises(ValueError, match=match):
            EmulatorCore(bus, DESCRIPTION, **options)
    finally:
        bus.shutdown()
