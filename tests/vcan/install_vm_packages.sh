#!/usr/bin/env bash
# Idempotently install the Debian packages needed by tests/vcan/vm_run.py.
#
# Only packages that are missing (per `dpkg -s`) are installed, and
# `apt-get update` runs only when something has to be installed.
#
# linux-image-amd64 puts a kernel in /boot and runs its postinst hooks
# (depmod, initramfs-tools / update-grub if present).  With
# --no-install-recommends no initramfs generator or bootloader is pulled in,
# so the hooks have nothing to do and succeed in a container.  The kernel is
# never booted by the host, only by QEMU (vm_run.py builds its own initramfs).
set -euo pipefail

PKGS=(qemu-system-x86 linux-image-amd64 busybox-static cpio kmod can-utils xz-utils)

missing=()
for p in "${PKGS[@]}"; do
    if ! dpkg -s "$p" >/dev/null 2>&1 || \
       ! dpkg -s "$p" 2>/dev/null | grep -q '^Status: install ok installed'; then
        missing+=("$p")
    fi
done

if [ "${#missing[@]}" -eq 0 ]; then
    echo "install_vm_packages: all packages present"
    exit 0
fi

SUDO=()
if [ "$(id -u)" -ne 0 ]; then
    SUDO=(sudo)
fi

echo "install_vm_packages: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends \
    -o Dpkg::Options::=--force-confdef -o Dpkg::Options::=--force-confold \
    "${missing[@]}"
echo "install_vm_packages: done"
