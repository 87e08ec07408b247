"""The VM's /init text and the initramfs archive, checked on the host (the archive is parsed here by hand)."""
from __future__ import annotations

import gzip
import re
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from vm import host_tools, initramfs  # noqa: E402
from vm.initramfs import InitSpec, init_script  # noqa: E402
from vm.job import JobFiles  # noqa: E402
from vm.machine import BootFiles, MachineSpec, qemu_argv  # noqa: E402

ORDER = ("virtio_ring", "virtio", "virtio_pci", "9pnet", "9pnet_virtio", "netfs", "fscache", "9p", "can",
         "can_raw", "can_dev", "vcan")


def test_init_is_valid_shell():
    path_text = init_script(InitSpec(modules=ORDER))
    done = subprocess.run(["sh", "-n"], input=path_text, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert path_text.startswith("#!/bin/sh\n")


def test_init_inserts_the_modules_in_the_given_order_before_mounting_the_share():
    text = init_script(InitSpec(modules=ORDER))
    loop = re.search(r"^for m in (.*); do\n\s+insmod \"/lib/modules/\$m\.ko\"", text, re.M)
    assert loop and tuple(loop[1].split()) == ORDER
    assert loop.start() < text.index("mount -t 9p")


def test_init_mounts_the_tree_and_the_job_folder_and_raises_each_channel():
    text = init_script(InitSpec(modules=ORDER, channels=("vcan0", "vcan7"), msize=262144))
    mounts = re.findall(r"mount -t 9p -o (\S+) (\S+) (\S+)", text)
    assert [(tag, target) for _, tag, target in mounts] == [(initramfs.SHARE_TAG, "/host"),
                                                            (initramfs.RUN_TAG, '"/host$run"')]
    for options, _, _ in mounts:
        assert {"trans=virtio", "version=9p2000.L", "msize=262144"} <= set(options.split(","))
    assert "cache=loose" in mounts[0][0] and "cache=none" in mounts[1][0]
    assert re.search(r"^for ch in vcan0 vcan7; do\n\s+ip link add dev \"\$ch\" type vcan && ip link set \"\$ch\" up",
                     text, re.M)


def test_init_runs_the_job_in_the_host_tree_and_leaves_its_exit_code_then_powers_off():
    text = init_script(InitSpec(modules=ORDER))
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    assert f'case "$word" in {initramfs.JOB_PARAM}=*)' in text
    run_at = lines.index('chroot /host /usr/bin/env -i /bin/sh "$job"')
    assert lines[run_at + 1] == 'echo $? > "/host$run/rc.part" && mv "/host$run/rc.part" "/host$run/rc"'
    assert lines[-2:] == ["sync", "poweroff -f"]
    assert lines.index('echo booted > "/host$run/booted"') < run_at
    for bind in ("/proc /host/proc", "/sys /host/sys", "/dev /host/dev"):
        assert f"mount -o bind {bind}" in text


def test_qemu_is_told_the_same_job_parameter_and_share_tags_the_init_reads(tmp_path):
    files = JobFiles(tmp_path / "run1")
    argv = qemu_argv("/usr/bin/qemu-system-x86_64", BootFiles(Path("/k/vmlinuz"), Path("/k/initrd.gz")),
                     MachineSpec(cpus=1, mem_mb=1024), files)
    assert argv[0] == "/usr/bin/qemu-system-x86_64"
    pairs = list(zip(argv[1::2], argv[2::2]))
    assert ("-accel", "tcg,thread=multi") in pairs and ("-nic", "none") in pairs
    assert ("-smp", "1") in pairs and ("-m", "1024") in pairs
    assert ("-kernel", "/k/vmlinuz") in pairs and ("-initrd", "/k/initrd.gz") in pairs
    append = dict(pairs)["-append"].split()
    assert f"{initramfs.JOB_PARAM}={files.script}" in append and "console=ttyS0" in append
    shares = [value for flag, value in pairs if flag == "-virtfs"]
    assert [dict(kv.split("=") for kv in s.split(",")[1:])["mount_tag"] for s in shares] == \
        [initramfs.SHARE_TAG, initramfs.RUN_TAG]
    assert f"path={files.folder}," in shares[1] and "path=/," in shares[0]
    assert not any("kvm" in a for a in argv)


def _read_newc(data: bytes) -> dict[str, tuple[int, int, bytes]]:
    """name -> (mode, uid, content) from a newc cpio archive."""
    entries, at = {}, 0
    while True:
        header = data[at:at + 110]
        assert header[:6] == b"070701", f"bad cpio magic at {at}"
        fields = [int(header[6 + 8 * i:14 + 8 * i], 16) for i in range(13)]
        mode, uid, size, namesize = fields[1], fields[2], fields[6], fields[11]
        name = data[at + 110:at + 110 + namesize - 1].decode()
        at = (at + 110 + namesize + 3) & ~3
        content = data[at:at + size]
        at = (at + size + 3) & ~3
        if name == "TRAILER!!!":
            return entries
        entries[name] = (mode, uid, content)


def test_the_archive_holds_init_busybox_its_applets_and_the_modules(tmp_path):
    cpio = host_tools.find_tools({"cpio": "cpio"})["cpio"]
    fake_busybox = tmp_path / "busybox"
    fake_busybox.write_bytes(b"\x7fELF busybox stand-in")
    text = init_script(InitSpec(modules=("can", "vcan")))
    out = initramfs.build(tmp_path / "out" / "initrd.gz", str(fake_busybox),
                          [("can", b"can module"), ("vcan", b"vcan module")], text, cpio)
    entries = _read_newc(gzip.decompress(out.read_bytes()))

    mode, uid, content = entries["init"]
    assert content.decode() == text and mode & 0o777 == 0o755 and mode & 0o170000 == 0o100000
    assert entries["bin/busybox"][2] == fake_busybox.read_bytes()
    for applet in ("sh", "mount", "insmod", "ip", "chroot", "poweroff"):
        mode, _, target = entries[f"bin/{applet}"]
        assert mode & 0o170000 == 0o120000 and target == b"busybox"  # symlinks to busybox
    assert entries["lib/modules/can.ko"][2] == b"can module"
    assert entries["lib/modules/vcan.ko"][2] == b"vcan module"
    for d in ("proc", "sys", "dev", "host"):
        assert entries[d][0] & 0o170000 == 0o040000
    assert {uid for _, uid, _ in entries.values()} == {0}
    assert [p.name for p in out.parent.iterdir()] == ["initrd.gz"]  # no half-built leftovers
