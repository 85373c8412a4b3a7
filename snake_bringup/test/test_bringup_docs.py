"""docs/on_the_robot.md stays true: its CAN frames, jog script, package lists, launch lines."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from snake_bringup import stacks
from snake_hw_bridge.core.protocol import DBC_PATH

REPO = Path(__file__).resolve().parents[2]
DOC = (REPO / 'docs' / 'on_the_robot.md').read_text()
DATABASE = cantools.database.load_file(DBC_PATH)


def decode(frame_id: int, data: bytes) -> tuple[str, dict]:
    message = DATABASE.get_message_by_frame_id(frame_id)
    return message.name, message.decode(data, decode_choices=False)


def test_raw_frames_in_the_doc_are_what_it_says():
    sent = {tuple(m) for m in re.findall(r'cansend can0 ([0-9A-F]{3})#([0-9A-F]*)', DOC)}
    decoded = {(name, *values.items()) for name, values in
               (decode(int(i, 16), bytes.fromhex(d)) for i, d in sent)}
    assert decoded == {('SYNC', ('SYNC_COUNTER', 0)), ('SYNC', ('SYNC_COUNTER', 1)),
                       ('ENABLE', ('ENABLE_COMMAND', 1)), ('ENABLE', ('ENABLE_COMMAND', 0)),
                       ('ESTOP', ('ESTOP_SOURCE', 0))}
    (heartbeat,) = re.findall(r'cangen can0 -I ([0-9A-F]{3}) -L (\d) -D ([0-9A-F]+) -g (\d+)',
                              DOC)
    frame_id, length, data, gap_ms = heartbeat
    assert decode(int(frame_id, 16), bytes.fromhex(data))[0] == 'HOST_HEARTBEAT'
    assert int(length) == DATABASE.get_message_by_name('HOST_HEARTBEAT').length
    assert int(gap_ms) == 20   # HEARTBEAT_PERIOD_S, well inside the 100 ms watchdog


@pytest.mark.parametrize('joint, target', [(1, 0.1), (6, -0.25)])
def test_jog_script_encodes_the_setpoint(joint, target):
    script = re.search(r"<<'EOF'\n(.*?)\n\s*EOF\n", DOC, re.S).group(1)
    script = '\n'.join(line.removeprefix('   ') for line in script.splitlines())
    result = subprocess.run([sys.executable, '-', str(DBC_PATH), str(joint), str(target)],
                            input=script, capture_output=True, text=True, check=True)
    frame_id, data = result.stdout.strip().split('#')
    name, values = decode(int(frame_id, 16), bytes.fromhex(data))
    assert f'JOINT_{joint}_POSITION' in values and name.startswith('SETPOINT_')
    assert values.pop(f'JOINT_{joint}_POSITION') == pytest.approx(target, abs=1e-4)
    assert all(value == 0 for value in values.values())


def _install_lines(tool: str) -> set[str]:
    block = re.search(r'### Native ROS 2 Jazzy\n\n```bash\n(.*?)```', DOC, re.S).group(1)
    words = set()
    for command in re.sub(r'\\\n', ' ', block).splitlines():
        if f'{tool} install' in command:
            words |= {w for w in command.split(f'{tool} install', 1)[1].split()
                      if not w.startswith('-')}
    return words


def test_native_install_matches_the_docker_image():
    dockerfile = (REPO / 'docker' / 'Dockerfile').read_text()
    apt = _install_lines('apt')
    assert apt, 'no apt install line found'
    for package in apt - {'ros-jazzy-ros-base'}:   # the image's base already has it
        assert re.search(rf'\b{re.escape(package)}\b', dockerfile), package
    pins = re.findall(r'([\w.-]+==[\w.]+)', dockerfile)
    assert _install_lines('pip') == set(pins)


def test_launch_lines_use_declared_arguments():
    for launch_file, arguments in re.findall(r'ros2 launch snake_bringup (\w+)\.launch\.py'
                                             r'((?: +\w+:=\S+)*)', DOC):
        declared = {a.name for a in stacks.launch_arguments(launch_file)}
        given = set(re.findall(r'(\w+):=', arguments))
        assert given <= declared, f'{launch_file}: {given - declared}'
    assert 'tools/can_up.sh can0' in DOC and (REPO / 'tools' / 'can_up.sh').is_file()
