#!/usr/bin/env python3
"""Run a command inside a throw-away QEMU VM that has a SocketCAN ``vcan0``.

    tests/vcan/vm_run.py [--timeout S] [--workdir DIR] [--cached SUBDIR]... [--cpus N]
                         [--memory-mib M] -- CMD...

This machine's kernel has no AF_CAN, so ``ip link add vcan0 type vcan`` fails
on the host.  The VM boots the stock Debian kernel (``linux-image-amd64``, which
ships ``vcan.ko`` and ``can-raw.ko``) under software emulation with an
initramfs built here from static busybox.  Inside the guest:

* the host's ``/`` is mounted read-only over virtio-9p, with tmpfs on ``/tmp``,
  ``/run`` and ``/dev/shm`` and tmpfs-backed overlays on ``/var`` and ``/root``
  (the host's Python lives under ``/root/.pyenv``, so ``/root`` must stay
  visible);
* DIR (default: the current directory) is mounted read-write over a second 9p
  share at the same path, so results written there reach the host;
* ``lo`` and ``vcan0`` are up, there is no other network device (``-nic none``);
* CMD runs with the caller's environment (plus ``SNAKE_VCAN_GUEST=1`` and
  loopback-only ROS discovery defaults, less the host's CPU tuning of OpenBLAS,
  ``HOST_CPU_TUNING``) and the caller's working directory.

Exit status: CMD's own, 124 when S seconds pass (the guest kills CMD's process
group; the host kills QEMU if the guest does not finish shortly after), 125
when the VM fails to boot or dies before CMD's status is known.  CMD's stdout
and stderr reach ours through two virtio consoles read from FIFOs (QEMU never
gets our own file descriptors: handed a regular file, it clobbers the caller's
output).  The kernel console goes to a log that is printed on boot failure or
with ``SNAKE_VCAN_DEBUG=1``.

The ELF ``vmlinux`` (extracted from the xz-compressed bzImage, which saves
about 2.5 s of in-guest decompression per boot) and the initramfs are cached
per kernel version under ``$SNAKE_VCAN_CACHE`` (default
``~/.cache/snake_vcan``).  Packages: see ``install_vm_packages.sh``.
"""
import argparse
import contextlib
import fcntl
import hashlib
import lzma
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

EXIT_TIMEOUT = 124
EXIT_BOOT_FAILURE = 125

# Loaded in this order in the guest; each one's dependencies come from
# `modprobe --show-depends`.  can-bcm: python-can's socketcan send_periodic.
GUEST_MODULES = ('virtio_pci', '9pnet_virtio', '9p', 'virtio_console',
                 'overlay', 'vcan', 'can_raw', 'can_bcm')

# Seconds from QEMU's start to a ready vcan0 before the boot counts as failed
# (a boot takes 2-4 s; TCG on a loaded machine can be several times slower).
BOOT_TIMEOUT_S = 120.0
# Seconds the host waits past the guest timeout for the guest to kill CMD and
# power off before it kills QEMU itself.
HOST_TIMEOUT_MARGIN_S = 30.0
POLL_INTERVAL_S = 0.05

QEMU = 'qemu-system-x86_64'
# Everything TCG can emulate except AVX, AVX2 and FMA: given those, glibc's
# libm and NumPy pick FMA code paths that TCG runs through slow soft-float
# helpers (measured in the guest: 8 sin() 80 us with FMA, 11 us without; one
# bridge + emulator cycle 285 ms vs 150-200 ms).  NumPy's x86-64-v2 baseline
# (SSE4.2, POPCNT) stays.
GUEST_CPU = 'max,-avx,-avx2,-fma'
BUSYBOX_CANDIDATES = ('/bin/busybox', '/usr/bin/busybox')

# The guest's /init.  Runs under busybox; reads /ctrl/config written by the
# host, runs /ctrl/command.sh chrooted into the host's root and writes the
# exit status to /ctrl/exit_code (the only reliable way out: QEMU's own exit
# status says nothing about the guest's command).
INIT_SCRIPT = r'''#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
fail() { echo "vm init: $*" >&2; echo "$*" > /ctrl/boot_error 2>/dev/null; sync; poweroff -f; }
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
for m in $(cat /lib/modules/load.order); do
    insmod "/lib/modules/$m" || fail "insmod $m"
done
P9='trans=virtio,version=9p2000.L,msize=512000'
mkdir -p /ctrl /newroot /ovl
mount -t 9p -o "$P9,cache=none" ctrl /ctrl || fail "mount ctrl share"
. /ctrl/config
R=/newroot
mount -t 9p -o "$P9,ro,cache=loose" hostroot $R || fail "mount host root"
mount -t tmpfs -o mode=755 tmpfs /ovl
# VM_CACHED: subdirectories of the workdir read through the cached root share
# (bound over the read-write share, which caches nothing but mmaps). Bound here,
# before a tmpfs covers /tmp, so that a workdir under /tmp (a CI clone) has them.
mkdir -p /ovl/ro_workdir
if [ -n "$VM_CACHED" ]; then
    mount --bind "$R$VM_WORKDIR" /ovl/ro_workdir || fail "bind $VM_WORKDIR from the host root"
fi
mount -t tmpfs -o mode=1777 tmpfs $R/tmp
mount -t tmpfs -o mode=755 tmpfs $R/run
for d in var root; do
    mkdir -p /ovl/$d/upper /ovl/$d/work
    mount -t overlay overlay \
        -o "lowerdir=$R/$d,upperdir=/ovl/$d/upper,workdir=/ovl/$d/work" $R/$d \
        || fail "overlay on /$d"
done
mount -t devtmpfs devtmpfs $R/dev
mkdir -p $R/dev/pts $R/dev/shm
mount -t devpts devpts $R/dev/pts
mount -t tmpfs -o mode=1777 tmpfs $R/dev/shm
mount -t proc proc $R/proc
mount -t sysfs sysfs $R/sys
mkdir -p "$R$VM_WORKDIR" 2>/dev/null
mount -t 9p -o "$P9,cache=mmap" work "$R$VM_WORKDIR" || fail "mount workdir $VM_WORKDIR"
for sub in $VM_CACHED; do
    mount --bind "/ovl/ro_workdir/$sub" "$R$VM_WORKDIR/$sub" || fail "bind cached $sub"
done
mkdir -p $R/run/vmctl
cp /ctrl/command.sh $R/run/vmctl/command.sh
hostname snake-vcan-vm
ip link set lo up || fail "lo up"
ip link add dev vcan0 type vcan || fail "add vcan0"
ip link set vcan0 up || fail "vcan0 up"
echo booted > /ctrl/booted
# setsid: CMD leads its own process group, so the timeout kills all of it.
setsid chroot $R /usr/bin/env -i /bin/sh /run/vmctl/command.sh \
    </dev/null >/dev/hvc0 2>/dev/hvc1 &
cmd_pid=$!
( sleep "$VM_TIMEOUT_S"; echo timeout > /ctrl/timed_out; kill -TERM -$cmd_pid
  sleep 5; kill -KILL -$cmd_pid ) </dev/null >/dev/null 2>&1 &
watchdog_pid=$!
wait $cmd_pid
rc=$?
[ -e /ctrl/timed_out ] && rc=124
kill $watchdog_pid 2>/dev/null
echo $rc > /ctrl/exit_code
sync
poweroff -f
'''


class VmError(RuntimeError):
    """The VM cannot be prepared on this machine (missing package, no kernel)."""


@dataclass(frozen=True)
class Kernel:
    version: str
    bzimage: Path


@dataclass(frozen=True)
class BootImages:
    vmlinux: Path
    initramfs: Path


def find_kernel() -> Kernel:
    """The newest /boot/vmlinuz-* whose modules include vcan."""
    candidates = []
    for bzimage in Path('/boot').glob('vmlinuz-*'):
        version = bzimage.name[len('vmlinuz-'):]
        if list(Path('/lib/modules', version).rglob('vcan.ko*')):
            candidates.append(Kernel(version, bzimage))
    if not candidates:
        raise VmError('no /boot/vmlinuz-* with vcan.ko (install linux-image-amd64)')
    return max(candidates, key=lambda k: k.bzimage.stat().st_mtime)


def extract_vmlinux(bzimage: Path) -> bytes:
    """The ELF kernel inside an xz-compressed bzImage.

    Hand-written because no library does it (the kernel's
    scripts/extract-vmlinux is not packaged): find the xz stream, decompress it.
    """
    data = bzimage.read_bytes()
    start = data.find(b'\xfd7zXZ\x00')
    while start >= 0:
        try:
            elf = lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(data[start:])
        except lzma.LZMAError:
            elf = b''
        if elf.startswith(b'\x7fELF'):
            return elf
        start = data.find(b'\xfd7zXZ\x00', start + 1)
    raise VmError(f'{bzimage}: no xz-compressed ELF payload (kernel not built with KERNEL_XZ?)')


def module_files(version: str) -> list[Path]:
    """The .ko files for GUEST_MODULES in load order, each dependency first."""
    ordered: list[Path] = []
    for module in GUEST_MODULES:
        shown = subprocess.run(['modprobe', '-S', version, '--show-depends', module],
                               check=True, capture_output=True, text=True).stdout
        for line in shown.splitlines():
            words = line.split()
            if words and words[0] == 'insmod':
                path = Path(words[1])
                if path not in ordered:
                    ordered.append(path)
    return ordered


def build_initramfs(version: str, dest: Path) -> None:
    """A newc cpio archive with static busybox, the modules and /init."""
    busybox = next((Path(p) for p in BUSYBOX_CANDIDATES if Path(p).is_file()), None)
    if busybox is None:
        raise VmError('static busybox not found (install busybox-static)')
    with tempfile.TemporaryDirectory() as staging_name:
        staging = Path(staging_name)
        for d in ('bin', 'dev', 'proc', 'sys', 'lib/modules'):
            (staging / d).mkdir(parents=True)
        shutil.copy2(busybox, staging / 'bin/busybox')
        names = []
        for ko in module_files(version):
            if ko.suffix != '.ko':
                raise VmError(f'{ko}: compressed modules are not supported by busybox insmod')
            shutil.copy2(ko, staging / 'lib/modules' / ko.name)
            names.append(ko.name)
        (staging / 'lib/modules/load.order').write_text('\n'.join(names) + '\n')
        init = staging / 'init'
        init.write_text(INIT_SCRIPT)
        init.chmod(0o755)
        listing = subprocess.run(['find', '.', '-mindepth', '1'], cwd=staging, check=True,
                                 capture_output=True).stdout
        with open(dest, 'wb') as out:
            subprocess.run(['cpio', '--quiet', '-o', '-H', 'newc', '--reproducible'],
                           cwd=staging, input=listing, stdout=out, check=True)


def cache_root() -> Path:
    default = Path.home() / '.cache' / 'snake_vcan'
    return Path(os.environ.get('SNAKE_VCAN_CACHE', default))


def boot_images(kernel: Kernel) -> BootImages:
    """The cached vmlinux and initramfs for KERNEL, built on first use.

    The key includes a hash of /init and the module list, so editing either
    rebuilds; a lock file keeps concurrent first runs from racing.
    """
    recipe = hashlib.sha256((INIT_SCRIPT + repr(GUEST_MODULES)).encode()).hexdigest()[:12]
    directory = cache_root() / f'{kernel.version}-{recipe}'
    directory.mkdir(parents=True, exist_ok=True)
    images = BootImages(directory / 'vmlinux', directory / 'initramfs.cpio')
    with open(directory / '.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not images.vmlinux.exists():
            partial = images.vmlinux.with_suffix('.partial')
            partial.write_bytes(extract_vmlinux(kernel.bzimage))
            partial.rename(images.vmlinux)
        if not images.initramfs.exists():
            partial = images.initramfs.with_suffix('.partial')
            build_initramfs(kernel.version, partial)
            partial.rename(images.initramfs)
    return images


_ENV_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*\Z')


def command_script(argv: list[str], cwd: str, env: dict[str, str]) -> str:
    """A /bin/sh script that recreates ENV and CWD, then execs ARGV.

    Names that are not shell identifiers (e.g. exported bash functions) are
    dropped: /bin/sh cannot export them and no test needs them.
    """
    lines = [f'cd {shlex.quote(cwd)} || exit 125']
    lines += [f'export {name}={shlex.quote(value)}'
              for name, value in sorted(env.items()) if _ENV_NAME.match(name)]
    lines.append('exec ' + shlex.join(argv))
    return '\n'.join(lines) + '\n'


# Variables that tune libraries for the host's processor. The guest's CPU is another
# (GUEST_CPU: no AVX2, no FMA), so OpenBLAS told it runs on e.g. a Haswell picks kernels
# the guest cannot execute and every NumPy import dies with SIGILL; unset, OpenBLAS
# detects the guest's CPU itself.
HOST_CPU_TUNING = ('OPENBLAS_CORETYPE', 'OPENBLAS_L2_SIZE')


def guest_environment(env: dict[str, str]) -> dict[str, str]:
    guest = {name: value for name, value in env.items() if name not in HOST_CPU_TUNING}
    guest.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    guest.setdefault('ROS_DOMAIN_ID', '0')
    guest['SNAKE_VCAN_GUEST'] = '1'
    return guest


def qemu_command(images: BootImages, run_dir: Path, workdir: Path, memory_mib: int,
                 cpus: int) -> list[str]:
    def share(tag: str, path: Path, *extra: str) -> list[str]:
        options = ','.join(('local', f'id={tag}', f'path={path}', 'security_model=none',
                            'multidevs=remap') + extra)
        return ['-fsdev', options, '-device', f'virtio-9p-pci,fsdev={tag},mount_tag={tag}']

    def console(name: str) -> list[str]:
        return ['-chardev', f'pipe,id={name},path={run_dir / name}',
                '-device', f'virtconsole,chardev={name}']

    # The pc machine, not microvm: microvm's guest has no HPET or ACPI PM
    # timer, so on a loaded host (TCG vCPU descheduled) the kernel fails to
    # calibrate its TSC against the PIT and hangs at boot.
    return [
        QEMU, '-M', 'pc', '-accel', 'tcg', '-cpu', GUEST_CPU, '-smp', str(cpus),
        '-m', str(memory_mib),
        '-nodefaults', '-no-user-config', '-display', 'none', '-nic', 'none', '-no-reboot',
        '-kernel', str(images.vmlinux), '-initrd', str(images.initramfs),
        '-append', 'console=ttyS0 panic=-1 mitigations=off no_timer_check '
        + ('printk.time=1' if _debug() else 'quiet loglevel=3'),
        '-serial', f'file:{run_dir / "console.log"}',
        *share('hostroot', Path('/'), 'readonly=on'),
        *share('work', workdir),
        *share('ctrl', run_dir / 'ctrl'),
        '-device', 'virtio-serial-pci',
        *console('stdout'), *console('stderr'),
    ]


class FifoPump(threading.Thread):
    """Copies a FIFO that QEMU writes to one of our output streams.

    QEMU's pipe chardev reads guest input from PATH.in and writes guest output
    to PATH.out (given one FIFO for both, it reads back its own output).  A
    writer end held here keeps the reader from seeing EOF before QEMU has
    opened the FIFO; `finish`, called once QEMU has exited, closes it, so the
    reader drains what is left and stops at EOF.
    """

    def __init__(self, path: Path, sink):
        super().__init__(daemon=True)
        os.mkfifo(path.with_suffix('.in'))
        output = path.with_suffix('.out')
        os.mkfifo(output)
        self._fd = os.open(output, os.O_RDONLY | os.O_NONBLOCK)
        os.set_blocking(self._fd, True)
        self._placeholder_writer = os.open(output, os.O_WRONLY)
        self._sink = sink

    def run(self):
        while chunk := os.read(self._fd, 65536):
            self._sink.write(chunk)
            self._sink.flush()
        os.close(self._fd)

    def finish(self):
        os.close(self._placeholder_writer)
        self.join()


def _raise_on_sigterm(signum, frame):
    raise SystemExit(128 + signum)


def run_in_vm(argv: list[str], *, timeout_s: float, workdir: Path, cwd: str,
              env: dict[str, str], cached: tuple[str, ...] = (), memory_mib: int = 3072,
              cpus: int = 1) -> int:
    """Run ARGV in a fresh VM; return its exit status (124 timeout, 125 boot failure).

    cached: subdirectories of WORKDIR that the guest only reads (e.g. ``.venv``),
    served from the root share, whose page and metadata cache makes Python
    imports about three times faster than through the uncached workdir share.
    """
    for sub in cached:
        if not (workdir / sub).is_dir() or sub.startswith('/') or len(sub.split()) != 1:
            raise VmError(f'--cached {sub!r}: not a subdirectory of {workdir} '
                          '(relative, no whitespace)')
    if shutil.which(QEMU) is None:
        raise VmError(f'{QEMU} not found (install qemu-system-x86)')
    images = boot_images(find_kernel())
    with tempfile.TemporaryDirectory(prefix='snake-vcan-') as run_name:
        run_dir = Path(run_name)
        ctrl = run_dir / 'ctrl'
        ctrl.mkdir()
        (ctrl / 'config').write_text(
            f'VM_WORKDIR={shlex.quote(str(workdir))}\nVM_TIMEOUT_S={int(timeout_s)}\n'
            f'VM_CACHED={shlex.quote(" ".join(cached))}\n')
        (ctrl / 'command.sh').write_text(command_script(argv, cwd, guest_environment(env)))
        pumps = [FifoPump(run_dir / 'stdout', sys.stdout.buffer),
                 FifoPump(run_dir / 'stderr', sys.stderr.buffer)]
        for pump in pumps:
            pump.start()
        qemu_log = run_dir / 'qemu.log'
        with open(qemu_log, 'wb') as qemu_output:
            qemu = subprocess.Popen(
                qemu_command(images, run_dir, workdir, memory_mib, cpus),
                stdin=subprocess.DEVNULL, stdout=qemu_output, stderr=subprocess.STDOUT)
        try:
            outcome = _supervise(qemu, ctrl, timeout_s)
        finally:
            if qemu.poll() is None:
                qemu.kill()
                qemu.wait()
            for pump in pumps:
                pump.finish()
        if outcome == 'timeout' or (ctrl / 'timed_out').exists():
            print(f'vm_run: timed out after {timeout_s:g} s', file=sys.stderr)
            return EXIT_TIMEOUT
        if _debug():
            _print_diagnostics(qemu_log, run_dir / 'console.log')
        exit_file = ctrl / 'exit_code'
        if exit_file.exists():
            return int(exit_file.read_text().strip())
        if outcome == 'boot_timeout':
            reason = f'not booted within {BOOT_TIMEOUT_S:g} s'
        elif (ctrl / 'boot_error').exists():
            reason = (ctrl / 'boot_error').read_text().strip()
        else:
            reason = 'the guest stopped before reporting an exit status'
        print(f'vm_run: VM failure: {reason} (QEMU exit {qemu.returncode})', file=sys.stderr)
        if not _debug():
            _print_diagnostics(qemu_log, run_dir / 'console.log')
        return EXIT_BOOT_FAILURE


def _supervise(qemu: subprocess.Popen, ctrl: Path, timeout_s: float) -> str:
    """Wait for QEMU to exit; kill it at the boot or run deadline.

    Returns 'exited', 'boot_timeout' or 'timeout'.
    """
    boot_deadline = time.monotonic() + BOOT_TIMEOUT_S
    run_deadline = None
    while True:
        try:
            qemu.wait(timeout=POLL_INTERVAL_S)
            return 'exited'
        except subprocess.TimeoutExpired:
            pass
        now = time.monotonic()
        if run_deadline is None and (ctrl / 'booted').exists():
            run_deadline = now + timeout_s + HOST_TIMEOUT_MARGIN_S
        if run_deadline is None and now > boot_deadline:
            qemu.kill()
            return 'boot_timeout'
        if run_deadline is not None and now > run_deadline:
            qemu.kill()
            return 'timeout'


def _debug() -> bool:
    return bool(os.environ.get('SNAKE_VCAN_DEBUG'))


def _print_diagnostics(qemu_log: Path, console_log: Path) -> None:
    for title, log in (('QEMU output', qemu_log), ('guest console (tail)', console_log)):
        lines = log.read_text(errors='replace').splitlines()[-60:] if log.exists() else []
        if lines:
            sys.stderr.write(f'--- {title} ---\n' + '\n'.join(lines) + '\n')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--timeout', type=float, default=600.0, metavar='S',
                        help='seconds CMD may run in the guest (default 600); then exit 124')
    parser.add_argument('--workdir', type=Path, default=None, metavar='DIR',
                        help='directory shared read-write at the same path (default: cwd)')
    parser.add_argument('--cached', action='append', default=[], metavar='SUBDIR',
                        help='subdirectory of DIR the guest only reads (e.g. .venv), served '
                             'from the cached read-only share; repeatable')
    parser.add_argument('--memory-mib', type=int, default=3072, metavar='M',
                        help='guest memory in MiB (default 3072)')
    parser.add_argument('--cpus', type=int, default=1, choices=(1, 2, 3, 4), metavar='N',
                        help='guest vCPUs (default 1: one Python process runs fastest; '
                             '2 helps several busy processes when the host has 2 idle cores)')
    parser.add_argument('command', nargs='+', metavar='CMD')
    args = parser.parse_args(argv)
    workdir = (args.workdir or Path.cwd()).resolve()
    if not workdir.is_dir():
        parser.error(f'--workdir {workdir}: not a directory')
    signal.signal(signal.SIGTERM, _raise_on_sigterm)
    started = time.monotonic()
    try:
        status = run_in_vm(args.command, timeout_s=args.timeout, workdir=workdir,
                           cwd=os.getcwd(), env=dict(os.environ), cached=tuple(args.cached),
                           memory_mib=args.memory_mib, cpus=args.cpus)
    except VmError as error:
        print(f'vm_run: cannot run the VM: {error}', file=sys.stderr)
        return EXIT_BOOT_FAILURE
    if os.environ.get('SNAKE_VCAN_DEBUG'):
        print(f'vm_run: {time.monotonic() - started:.1f} s, exit {status}', file=sys.stderr)
    return status


if __name__ == '__main__':
    with contextlib.suppress(BrokenPipeError):
        sys.exit(main())
