"""vm_run.py itself, from the host: each test boots a VM (runs on the host side only)."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import cantools
import numpy as np
import pytest

from snake_hw_bridge.core import protocol

VM_RUN = Path(__file__).resolve().parent / 'vm_run.py'
# s: a boot takes 3-8 s here; TCG on a loaded machine can take several times that.
DEADLINE_S = 240.0

pytestmark = pytest.mark.slow


def vm_run(*command: str, options=(), cwd: Path, env: dict | None = None):
    return subprocess.run([sys.executable, str(VM_RUN), *options, '--', *command],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=DEADLINE_S)


def test_vcan0_is_up_and_there_is_no_other_network(tmp_path):
    result = vm_run('sh', '-c', 'ip -details link show vcan0; echo ---; ip -o link show',
                    cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    details, listing = result.stdout.split('---\n')
    assert 'vcan0: <NOARP,UP,LOWER_UP>' in details
    assert re.search(r'^\s+vcan\b', details, re.MULTILINE), details   # the link kind
    links = listing.splitlines()
    assert [line.split(': ')[1] for line in links] == ['lo', 'vcan0'], listing
    assert '<LOOPBACK,UP,LOWER_UP>' in links[0]


def test_exit_status_environment_cwd_and_both_streams_pass_through(tmp_path):
    # The workdir is under /tmp, like a CI clone: the guest's own /tmp is a tmpfs.
    workdir = tmp_path / 'work dir'
    (workdir / 'sub').mkdir(parents=True)
    (workdir / 'cached').mkdir()
    (workdir / 'cached' / 'data.txt').write_text('read through the cached share\n')
    value = "two words, 'quotes', $dollar\nand a second line"
    env = {**os.environ, 'SNAKE_PROBE': value}
    script = ('printf "%s" "$SNAKE_PROBE" > probe.txt; pwd; echo to-stderr >&2; '
              'cat "$1/cached/data.txt" >&2; echo written > "$1/from_guest.txt"; exit 7')
    result = vm_run('sh', '-c', script, 'sh', str(workdir), cwd=workdir / 'sub', env=env,
                    options=['--workdir', str(workdir), '--cached', 'cached'])
    assert result.returncode == 7, result.stderr
    assert result.stdout.splitlines() == [str(workdir / 'sub')]
    assert 'to-stderr' in result.stderr and 'to-stderr' not in result.stdout
    assert 'read through the cached share' in result.stderr
    # The guest wrote through the read-write share: the host sees it after the run.
    assert (workdir / 'sub' / 'probe.txt').read_text() == value
    assert (workdir / 'from_guest.txt').read_text() == 'written\n'


def test_the_guest_runs_numpy_when_the_host_tunes_openblas_for_its_own_cpu():
    """A host that exports OpenBLAS's tuning for its processor (OPENBLAS_CORETYPE=Haswell
    on some machines of this kind) must not hand it to the guest, whose CPU has no AVX2
    or FMA: there OpenBLAS's Haswell kernels die with SIGILL (exit 132)."""
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, 'OPENBLAS_CORETYPE': 'Haswell', 'OPENBLAS_L2_SIZE': '512'}
    script = ('import os, numpy as np; a = np.random.default_rng(1).random((200, 200)); '
              'print(repr(os.environ.get("OPENBLAS_CORETYPE")), float((a @ a).trace()))')
    result = vm_run(sys.executable, '-c', script, cwd=root, env=env,
                    options=['--workdir', str(root), '--cached', '.venv', '--timeout', '200'])
    assert result.returncode == 0, result.stdout + result.stderr
    tuning, trace = result.stdout.split()
    rng = np.random.default_rng(1).random((200, 200))
    assert tuning == 'None'
    assert float(trace) == pytest.approx(float((rng @ rng).trace()), rel=1e-12)


def test_the_host_root_is_read_only_in_the_guest(tmp_path):
    result = vm_run('sh', '-c', 'touch /etc/snake_vcan_probe', cwd=tmp_path)
    assert result.returncode != 0
    assert 'Read-only file system' in result.stderr
    assert not Path('/etc/snake_vcan_probe').exists()


def test_timeout_kills_the_command_and_exits_124(tmp_path):
    started = time.monotonic()
    result = vm_run('sleep', '600', options=['--timeout', '3'], cwd=tmp_path)
    assert result.returncode == 124, result.stderr
    assert 'timed out after 3 s' in result.stderr
    assert time.monotonic() - started < 120.0


def test_socketcan_round_trip_through_the_kernel_decodes_with_the_dbc(tmp_path):
    """Every DBC frame crosses vcan0 between two python-can socketcan buses;
    candump's log decodes to the values sent; a cansend wrong-length frame is
    classified by the bridge's decoder (tests/vcan/socketcan_roundtrip.py)."""
    root = Path(__file__).resolve().parents[2]
    result = vm_run(sys.executable, str(Path(__file__).with_name('socketcan_roundtrip.py')),
                    cwd=root, options=['--workdir', str(root), '--timeout', '200'])
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary['frames_sent'] == len(cantools.database.load_file(str(protocol.DBC_PATH)).messages)
    assert summary['received'] == summary['logged_by_candump'] == summary['frames_sent']
    assert summary['mismatched'] == [] and summary['wrong_length_rejected'] is True
