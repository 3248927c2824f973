"""The guest's /init: load modules, bring vcan0 up, mount the host root over 9p, run the job."""

from __future__ import annotations

from collections.abc import Sequence

FAIL_MARKER = "@@abs-bench-vm:fail@@"
JOB_PARAM = "abs_bench_job"  # kernel command line: abs_bench_job=/var/tmp/.../job.sh

# Kept as one template so that any change to it changes the initramfs cache key.
# Rules learnt the hard way: modules strictly in dependency order; the guest's
# own proc/sys/dev are moved over the host's (seen through 9p) before switch_root; after
# switch_root the initramfs is gone, so the last stage uses the host's /bin/sh and sync.
INIT_TEMPLATE = r"""#!/bin/busybox sh
# /init of the abs-bench vcan guest, written by tools.vcan_vm.initscript.
/bin/busybox mkdir -p /bin /dev /proc /sys /newroot
/bin/busybox --install -s /bin
export PATH=/bin
mount -t devtmpfs devtmpfs /dev
exec </dev/console >/dev/console 2>&1

fail() {
    echo "@FAIL@ $*"
    echo o >/proc/sysrq-trigger
    sleep 30
    exit 1
}

mount -t proc proc /proc || fail "mount proc failed"
mount -t sysfs sysfs /sys || fail "mount sysfs failed"
mkdir -p /dev/pts /dev/shm
mount -t devpts devpts /dev/pts
mount -t tmpfs -o mode=1777 tmpfs /dev/shm

for m in @MODULES@; do
    insmod "/lib/modules/$m.ko" || fail "insmod $m failed"
done

ip link set up dev lo
ip link add dev vcan0 type vcan || fail "ip link add dev vcan0 type vcan failed"
ip link set vcan0 mtu 72 || fail "ip link set vcan0 mtu 72 failed"
ip link set up vcan0 || fail "ip link set up vcan0 failed"

job=
for arg in $(cat /proc/cmdline); do
    case "$arg" in @PARAM@=*) job="${arg#@PARAM@=}" ;; esac
done
[ -n "$job" ] || fail "no @PARAM@= on the kernel command line"

mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 hostroot /newroot \
    || fail "mounting the host root over 9p failed"
[ -f "/newroot$job" ] || fail "job file $job not found on the host root"
for d in dev proc sys; do
    mount -o move "/$d" "/newroot/$d" || fail "moving /$d into the host root failed"
done
exec switch_root /newroot /bin/sh -c \
    '/bin/sh "$1"; sync; echo o >/proc/sysrq-trigger; sleep 30' abs-bench-guest "$job"
"""


def render_init(module_stems: Sequence[str]) -> str:
    """The /init script that insmods ``module_stems`` (files /lib/modules/STEM.ko) in order."""
    for stem in module_stems:
        if not stem or any(c.isspace() or c in "\"'$`\\;&|<>*?" for c in stem):
            raise ValueError(f"unsafe module file name: {stem!r}")
    return (
        INIT_TEMPLATE.replace("@MODULES@", " ".join(module_stems))
        .replace("@FAIL@", FAIL_MARKER)
        .replace("@PARAM@", JOB_PARAM)
    )
