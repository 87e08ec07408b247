#!/usr/bin/env python3
"""Run a command inside a small qemu VM whose kernel has SocketCAN, with vcan0 and vcan1 up.

    python tools/vcan_vm.py [--timeout SECONDS] [--cpus N] [--mem MB] -- COMMAND [ARGS...]

The VM boots Debian's standard kernel (fetched once, never installed on the host) with a busybox initramfs,
mounts the host's whole tree over 9p and runs COMMAND there in the same directory, with the environment that
picks Python and its packages, so the host's own Python and site-packages run inside. The command's stdout and
stderr are streamed as it writes them; the exit code is the command's. A timeout (boot plus command) kills qemu
and exits 124. Everything it boots from is cached in HIL_CACHE (default ~/.cache/hil-gateway/vm).

As an API: ``run(["python", "-c", "..."], timeout=300) -> VmResult(returncode, stdout, stderr, boot_seconds)``.
Code runs about 35x slower inside (TCG emulation): use it to check behaviour across processes, not speed.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from vm import host_tools, prepare as _prepare  # noqa: E402
from vm.errors import UsageError, VmError, VmTimeout  # noqa: E402
from vm.job import Job, JobFiles, guest_env, job_script  # noqa: E402
from vm.machine import BootFiles, MachineSpec, boot, qemu_argv  # noqa: E402

CHANNELS = ("vcan0", "vcan1")
DEFAULT_TIMEOUT = 600.0
TIMEOUT_EXIT = 124  # as timeout(1)
ERROR_EXIT = 2


@dataclass(frozen=True)
class VmResult:
    returncode: int      # the command's exit code
    stdout: str
    stderr: str
    boot_seconds: float  # qemu start to the job starting


def prepare(env: dict[str, str] | None = None) -> BootFiles:
    """Check the host programs, then fetch and build what the VM boots from (cached after the first time)."""
    tools = host_tools.find_tools(host_tools.VM_TOOLS)
    busybox = host_tools.static_busybox(tools["busybox"])
    return _prepare.prepare(tools, busybox, CHANNELS, _prepare.cache_dir(env))


def run(argv: list[str], *, timeout: float = DEFAULT_TIMEOUT, cpus: int = 2, mem_mb: int = 2048,
        cwd: str | None = None, env: dict[str, str] | None = None, stream: bool = False) -> VmResult:
    """Run argv in the VM and wait. timeout (s) covers boot and command, not the first-use preparation.

    Raises VmTimeout (with the output so far) when time runs out, VmBootError when the VM stops without the
    command's exit code, MissingToolError/PrepareError when it cannot be set up, UsageError for bad arguments.
    """
    if not argv:
        raise UsageError("no command given (put it after --)")
    if not timeout > 0:
        raise UsageError(f"--timeout {timeout}: expected a positive number of seconds")
    machine = MachineSpec(cpus=cpus, mem_mb=mem_mb)
    host_env = dict(os.environ if env is None else env)
    boot_files = prepare(host_env)
    qemu = host_tools.find_tools({"qemu-system-x86_64": "qemu-system-x86"})["qemu-system-x86_64"]
    job = Job(tuple(argv), os.path.abspath(cwd or os.getcwd()), guest_env(host_env))

    runs = _prepare.cache_dir(host_env) / "runs"
    _prune(runs)
    folder = runs / f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}"
    folder.mkdir(parents=True)
    files = JobFiles(folder)
    files.script.write_text(job_script(job, files))
    try:
        outcome = boot(qemu_argv(qemu, boot_files, machine, files), files, timeout, stream)
    except VmTimeout as exc:
        if exc.boot_seconds is not None:  # it booted: the console says nothing the output does not
            shutil.rmtree(folder, ignore_errors=True)
        raise
    result = VmResult(outcome.returncode, _read(files.stdout), _read(files.stderr), outcome.boot_seconds)
    shutil.rmtree(folder, ignore_errors=True)  # kept only when the VM failed, for its console log
    return result


def _prune(runs: Path, keep_seconds: float = 86400.0) -> None:
    """Folders of failed runs are kept for their console log, for a day."""
    if not runs.is_dir():
        return
    now = time.time()
    for old in runs.iterdir():
        try:
            if now - old.stat().st_mtime > keep_seconds:
                shutil.rmtree(old, ignore_errors=True)
        except FileNotFoundError:
            pass


def _read(path: Path) -> str:
    try:
        return path.read_bytes().decode(errors="replace")
    except FileNotFoundError:
        return ""


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """Options before `--`, the command after it (or from the first word that is not an option)."""
    parser = _ArgumentParser(prog="vcan_vm.py", description="Run a command in a small VM with vcan0 up.")
    parser.add_argument("--timeout", type=_positive_float, default=DEFAULT_TIMEOUT,
                        help=f"seconds for boot and command together (default {DEFAULT_TIMEOUT:g})")
    parser.add_argument("--cpus", type=int, default=2, help="virtual CPUs (default 2)")
    parser.add_argument("--mem", type=int, default=2048, help="memory in MB (default 2048)")
    parser.add_argument("--quiet", action="store_true", help="do not print the boot time at the end")
    if "--" in argv:
        split = argv.index("--")
        options, command = parser.parse_args(argv[:split]), argv[split + 1:]
    else:
        parser.add_argument("command", nargs=argparse.REMAINDER)
        options = parser.parse_args(argv)
        command = options.command
    if not command:
        raise UsageError("no command given: vcan_vm.py [OPTIONS] -- COMMAND [ARGS...]")
    MachineSpec(cpus=options.cpus, mem_mb=options.mem)
    return options, command


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str):  # one line through the same path as every other error
        raise UsageError(message)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive number of seconds")
    return value


def main(argv: list[str] | None = None) -> int:
    try:
        options, command = parse_args(sys.argv[1:] if argv is None else argv)
        result = run(command, timeout=options.timeout, cpus=options.cpus, mem_mb=options.mem, stream=True)
    except VmTimeout as exc:
        print(f"vcan_vm: {exc}", file=sys.stderr)
        return TIMEOUT_EXIT
    except VmError as exc:
        print(f"vcan_vm: {exc}", file=sys.stderr)
        return ERROR_EXIT
    except KeyboardInterrupt:
        print("vcan_vm: interrupted; qemu stopped", file=sys.stderr)
        return 130
    if not options.quiet:
        print(f"vcan_vm: VM booted in {result.boot_seconds:.1f} s; command exit code {result.returncode}",
              file=sys.stderr)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
