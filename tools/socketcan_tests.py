#!/usr/bin/env python3
"""Run the socketcan-marked tests on real SocketCAN: directly where vcan0 exists or can be created,
else inside the small VM of tools/vcan_vm.py.

    python tools/socketcan_tests.py [--timeout SECONDS] [--vm | --direct] [--cpus N] [--mem MB] [PYTEST ARGS...]

Exits with pytest's exit code; 124 when the time limit (everything included, default 900 s) runs out;
2 when it cannot run at all (a missing program, the VM not coming up), with one line saying why.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
REPO = TOOLS.parent
sys.path.insert(0, str(TOOLS))

import vcan_vm  # noqa: E402
from vm import host_tools  # noqa: E402
from vm.errors import UsageError, VmError, VmTimeout  # noqa: E402

DEFAULT_TIMEOUT = 900.0
CHANNELS = ("vcan0", "vcan1")


def pytest_argv(python: str, extra: list[str]) -> list[str]:
    # -m socketcan after the project's addopts (-m 'not socketcan'): the last -m wins
    return [python, "-m", "pytest", "-m", "socketcan", "tests/socketcan", *extra]


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    parser = _ArgumentParser(prog="socketcan_tests.py", allow_abbrev=False,
                             description="Run `pytest -m socketcan tests/socketcan` on real SocketCAN.")
    parser.add_argument("--timeout", type=vcan_vm._positive_float, default=DEFAULT_TIMEOUT,
                        help=f"seconds for everything (default {DEFAULT_TIMEOUT:g})")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--vm", action="store_true", help="use the VM even where vcan0 could be had here")
    where.add_argument("--direct", action="store_true", help="never use the VM; fail if vcan0 cannot be had")
    parser.add_argument("--cpus", type=int, default=2, help="VM CPUs (default 2)")
    parser.add_argument("--mem", type=int, default=2048, help="VM memory in MB (default 2048)")
    return parser.parse_known_args(argv)


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str):
        raise UsageError(message)


def have_links(channels=CHANNELS, sysfs: Path = Path("/sys/class/net")) -> bool:
    return all((sysfs / ch).exists() for ch in channels)


def try_create_links(channels=CHANNELS) -> bool:
    """Make the vcan links here if the kernel has vcan and we may (root); False where it cannot."""
    subprocess.run(["modprobe", "vcan"], capture_output=True)
    for ch in channels:
        if Path("/sys/class/net", ch).exists():
            continue
        made = subprocess.run(["ip", "link", "add", "dev", ch, "type", "vcan"], capture_output=True)
        if made.returncode != 0:
            return False
        subprocess.run(["ip", "link", "set", ch, "up"], capture_output=True)
    return have_links(channels)


def _run_direct(argv: list[str], timeout: float) -> int:
    try:
        return subprocess.run(argv, cwd=REPO, timeout=timeout).returncode
    except subprocess.TimeoutExpired:
        raise VmTimeout(f"pytest took longer than {timeout:g} s; stopped") from None


def main(argv: list[str] | None = None) -> int:
    start = time.monotonic()
    try:
        options, extra = parse_args(sys.argv[1:] if argv is None else argv)
        host_tools.find_tools(host_tools.CAN_TOOLS)  # the tests drive cansend and candump
        command = pytest_argv(sys.executable, extra)
        direct = not options.vm and (have_links() or try_create_links())
        if options.direct and not direct:
            raise UsageError(f"--direct: {', '.join(CHANNELS)} do not exist and cannot be created here")
        if direct:
            returncode = _run_direct(command, options.timeout)
            where = "on this machine's vcan0"
        else:
            vcan_vm.prepare()
            left = options.timeout - (time.monotonic() - start)
            if left <= 0:
                raise VmTimeout(f"preparing the VM used up the {options.timeout:g} s")
            result = vcan_vm.run(command, timeout=left, cpus=options.cpus, mem_mb=options.mem, cwd=str(REPO),
                                 stream=True)
            returncode = result.returncode
            where = f"in the VM (boot {result.boot_seconds:.1f} s)"
    except VmTimeout as exc:
        print(f"socketcan_tests: the {options.timeout:g} s for the whole run ran out: {exc}", file=sys.stderr)
        return vcan_vm.TIMEOUT_EXIT
    except VmError as exc:
        print(f"socketcan_tests: {exc}", file=sys.stderr)
        return vcan_vm.ERROR_EXIT
    print(f"socketcan_tests: pytest exit {returncode} {where}, {time.monotonic() - start:.1f} s in all",
          file=sys.stderr)
    return returncode


if __name__ == "__main__":
    sys.exit(main())
