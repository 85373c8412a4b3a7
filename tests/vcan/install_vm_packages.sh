#!/usr/bin/env bash
# Idempotently install the Debian packages that tests/vcan/vm_run.py needs.
#
# Only packages that are missing are installed, and `apt-get update` runs only
# when something has to be installed (sudo when not root).  Exit status 0 when
# all are present afterwards; non-zero (apt's) otherwise.
#
# linux-image-amd64 brings initramfs-tools, whose hook builds an initrd in
# /boot that nothing uses: vm_run.py builds its own small initramfs.  The
# kernel is never booted by the host, only by QEMU.  About a minute on a
# fresh machine.
set -euo pipefail

PKGS=(qemu-system-x86 linux-image-amd64 busybox-static cpio kmod can-utils)

missing=()
for p in "${PKGS[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
        missing+=("$p")
    fi
done

if [ "${#missing[@]}" -eq 0 ]; then
    echo "install_vm_packages: all packages present"
    exit 0
fi

SUDO=()
if [ "$(id -u)" -ne 0 ]; then
    SUDO=(sudo -n)
fi

echo "install_vm_packages: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends \
    -o Dpkg::Options::=--force-confdef -o Dpkg::Options::=--force-confold \
    "${missing[@]}" >/dev/null
echo "install_vm_packages: done"
