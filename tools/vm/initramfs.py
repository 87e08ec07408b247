"""The initramfs: static busybox, the modules, and an /init that brings CAN up and runs one job from the host."""
from __future__ import annotations

import gzip
import os
import shlex
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .errors import PrepareError

APPLETS = ("sh", "mount", "insmod", "ip", "chroot", "poweroff", "mkdir", "cat", "echo", "mv", "sync")
JOB_PARAM = "hil.job"   # kernel command line: hil.job=/abs/path/on/the/host/job.sh
SHARE_TAG = "host"      # qemu -virtfs mount_tag of the host's whole tree
RUN_TAG = "run"         # ... and of the job's folder, mounted over its own path in that tree


@dataclass(frozen=True)
class InitSpec:
    """What /init does: insert these modules in this order, mount the share, create these vcan links."""
    modules: tuple[str, ...]
    channels: tuple[str, ...] = ("vcan0", "vcan1")
    msize: int = 512000  # 9p message size; larger than the default makes reads through the share far faster


def init_script(spec: InitSpec) -> str:
    """Text of /init (busybox sh). The job and its results live in one folder on the share:
    the host writes job.sh there; /init writes `booted`, then `rc` (the exit code) or `vm-error` (one line)."""
    modules = " ".join(shlex.quote(m) for m in spec.modules)
    channels = " ".join(shlex.quote(c) for c in spec.channels)
    return f"""#!/bin/sh
# /init of the vcan VM, written by tools/vm/initramfs.py: CAN up, one job from the host, power off.
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev

job=
for word in $(cat /proc/cmdline); do
    case "$word" in {JOB_PARAM}=*) job="${{word#{JOB_PARAM}=}}" ;; esac
done
run="${{job%/*}}"

# Say why on the console and, once the share is up, in vm-error for the host; then stop.
fail() {{
    echo "vcan-vm: $*" > /dev/console
    if [ -n "$run" ] && [ -d "/host$run" ]; then echo "$*" > "/host$run/vm-error"; fi
    sync
    poweroff -f
}}

for m in {modules}; do
    insmod "/lib/modules/$m.ko" || fail "insmod $m.ko failed"
done
# The tree with the page cache on (cache=loose): Python imports run twice as fast. The job's folder without it
# (cache=none), so that what the command writes there reaches the host as it is written.
mount -t 9p -o trans=virtio,version=9p2000.L,msize={spec.msize},cache=loose {SHARE_TAG} /host \\
    || fail "cannot mount the host's files (9p tag {SHARE_TAG})"
[ -n "$job" ] || fail "no {JOB_PARAM}=PATH on the kernel command line"
mount -t 9p -o trans=virtio,version=9p2000.L,msize={spec.msize},cache=none {RUN_TAG} "/host$run" \\
    || fail "cannot mount the job folder $run (9p tag {RUN_TAG})"
[ -f "/host$job" ] || fail "job file $job is not on the share"

ip link set lo up
for ch in {channels}; do
    ip link add dev "$ch" type vcan && ip link set "$ch" up || fail "cannot create $ch"
done

# The job runs in the host's own tree, with this kernel's /proc, /sys and /dev.
mount -o bind /proc /host/proc && mount -o bind /sys /host/sys && mount -o bind /dev /host/dev \\
    || fail "cannot bind /proc, /sys, /dev into the host tree"
mkdir -p /host/dev/shm /host/dev/pts
mount -t tmpfs -o mode=1777 shm /host/dev/shm
mount -t devpts devpts /host/dev/pts

echo booted > "/host$run/booted"
chroot /host /usr/bin/env -i /bin/sh "$job"
echo $? > "/host$run/rc.part" && mv "/host$run/rc.part" "/host$run/rc"
sync
poweroff -f
"""


def build(out: Path, busybox: str, modules: list[tuple[str, bytes]], init_text: str, cpio: str) -> Path:
    """Pack the initramfs (newc cpio, gzip) at out, atomically: a half-written one is never left behind."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="initramfs-", dir=out.parent) as tmp:
        root = Path(tmp) / "root"
        for d in ("bin", "lib/modules", "proc", "sys", "dev", "host", "tmp"):
            (root / d).mkdir(parents=True)
        (root / "bin" / "busybox").write_bytes(Path(busybox).read_bytes())
        (root / "bin" / "busybox").chmod(0o755)
        for applet in APPLETS:
            (root / "bin" / applet).symlink_to("busybox")
        for name, data in modules:
            (root / "lib" / "modules" / f"{name}.ko").write_bytes(data)
        (root / "init").write_text(init_text)
        (root / "init").chmod(0o755)

        names = sorted(str(p.relative_to(root)) for p in root.rglob("*"))
        listing = ("\n".join([".", *names]) + "\n").encode()
        try:
            packed = subprocess.run([cpio, "-o", "-H", "newc", "-R", "0:0", "--quiet"], cwd=root,
                                    input=listing, capture_output=True, check=True, timeout=120).stdout
        except subprocess.CalledProcessError as exc:
            reason = exc.stderr.decode(errors="replace").strip().splitlines()
            raise PrepareError(f"packing the initramfs: cpio failed: {reason[-1] if reason else exc.returncode}")
        partial = Path(tmp) / "initrd.gz"
        with gzip.open(partial, "wb", compresslevel=6) as f:
            f.write(packed)
        os.replace(partial, out)
    return out
