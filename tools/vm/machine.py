"""The qemu machine: its command line, and one boot that runs a job and ends (or is killed at a deadline)."""
from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from .errors import UsageError, VmBootError, VmTimeout
from .initramfs import JOB_PARAM, RUN_TAG, SHARE_TAG
from .job import JobFiles

_POLL = 0.1  # s between looks at the output files


@dataclass(frozen=True)
class MachineSpec:
    cpus: int = 2
    mem_mb: int = 2048

    def __post_init__(self):
        if not 1 <= self.cpus <= 64:
            raise UsageError(f"--cpus {self.cpus}: expected 1..64")
        if not 256 <= self.mem_mb <= 65536:
            raise UsageError(f"--mem {self.mem_mb}: expected 256..65536 MB")


@dataclass(frozen=True)
class BootFiles:
    vmlinuz: Path
    initrd: Path


def qemu_argv(qemu: str, boot: BootFiles, machine: MachineSpec, files: JobFiles) -> list[str]:
    # TCG, not KVM: /dev/kvm exists on these machines but nested KVM hangs after "Probing EDD".
    # The whole host tree is shared so that the job sees the same paths, Python and site-packages.
    return [qemu, "-accel", "tcg,thread=multi", "-cpu", "max",
            "-m", str(machine.mem_mb), "-smp", str(machine.cpus),
            "-nodefaults", "-display", "none", "-no-reboot", "-monitor", "none",
            "-serial", f"file:{files.console}",
            "-kernel", str(boot.vmlinuz), "-initrd", str(boot.initrd),
            "-append", f"console=ttyS0 panic=-1 quiet {JOB_PARAM}={files.script}",
            "-virtfs", f"local,path=/,mount_tag={SHARE_TAG},security_model=passthrough,multidevs=remap",
            "-virtfs", f"local,path={files.folder},mount_tag={RUN_TAG},security_model=passthrough",
            "-nic", "none"]


@dataclass
class BootOutcome:
    returncode: int
    boot_seconds: float


class _Follower:
    """Copies what the job appends to one output file to a host stream, as it comes."""

    def __init__(self, path: Path, sink: BinaryIO | None):
        self.path, self.sink, self.offset = path, sink, 0

    def pump(self) -> None:
        if self.sink is None or not self.path.exists():
            return
        with open(self.path, "rb") as f:
            f.seek(self.offset)
            chunk = f.read()
        if chunk:
            self.offset += len(chunk)
            self.sink.write(chunk)
            self.sink.flush()


def boot(argv: list[str], files: JobFiles, timeout: float, stream: bool) -> BootOutcome:
    """Run qemu until the VM powers off; the job's exit code comes from the rc file it leaves."""
    followers = [_Follower(files.stdout, sys.stdout.buffer if stream else None),
                 _Follower(files.stderr, sys.stderr.buffer if stream else None)]
    start = time.monotonic()
    booted_at = None
    with open(files.qemu_log, "wb") as qlog:
        try:
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=qlog, stderr=subprocess.STDOUT)
        except OSError as exc:
            raise VmBootError(f"cannot start {argv[0]}: {exc}") from exc
        try:
            while proc.poll() is None:
                if booted_at is None and files.booted.exists():
                    booted_at = time.monotonic()
                for f in followers:
                    f.pump()
                elapsed = time.monotonic() - start
                if elapsed > timeout:
                    proc.kill()
                    proc.wait()
                    raise _timeout(files, timeout, start, booted_at)
                time.sleep(_POLL)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    if booted_at is None and files.booted.exists():
        booted_at = time.monotonic()
    for f in followers:
        f.pump()
    boot_seconds = (booted_at - start) if booted_at is not None else float("nan")
    if files.rc.exists():
        return BootOutcome(int(files.rc.read_text().strip() or 255), boot_seconds)
    raise VmBootError(_why_no_rc(files, proc.returncode))


def _timeout(files: JobFiles, timeout: float, start: float, booted_at: float | None) -> VmTimeout:
    if booted_at is None:
        message = f"timed out after {timeout:.1f} s before the VM had booted; qemu killed; console: {files.console}"
    else:
        message = (f"timed out after {timeout:.1f} s (boot {booted_at - start:.1f} s, then the command); "
                   f"qemu killed")
    return VmTimeout(message, _text(files.stdout), _text(files.stderr),
                     None if booted_at is None else booted_at - start)


def _why_no_rc(files: JobFiles, qemu_rc: int) -> str:
    if files.vm_error.exists():
        return f"inside the VM: {files.vm_error.read_text().strip()} (console: {files.console})"
    if qemu_rc != 0:
        lines = [line for line in _text(files.qemu_log).splitlines() if line.strip()]
        reason = lines[-1].strip() if lines else f"exit code {qemu_rc}"
        return f"qemu failed: {reason}"
    stage = "after booting" if files.booted.exists() else "while booting"
    return f"the VM stopped {stage} without an exit code for the command; console: {files.console}"


def _text(path: Path) -> str:
    try:
        return path.read_bytes().decode(errors="replace")
    except FileNotFoundError:
        return ""
