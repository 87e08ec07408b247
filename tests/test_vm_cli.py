"""Argument handling of tools/vcan_vm.py and tools/socketcan_tests.py, host-program checks, kernel names."""
from __future__ import annotations

import struct
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

import socketcan_tests  # noqa: E402
import vcan_vm  # noqa: E402
from vm import host_tools, kernel, prepare  # noqa: E402
from vm.errors import MissingToolError, PrepareError, UsageError  # noqa: E402


def test_options_before_the_double_dash_command_after_it():
    options, command = vcan_vm.parse_args(["--timeout", "90", "--cpus", "1", "--mem", "1024", "--",
                                           "python", "-m", "pytest", "--timeout", "3"])
    assert (options.timeout, options.cpus, options.mem) == (90.0, 1, 1024)
    assert command == ["python", "-m", "pytest", "--timeout", "3"]


def test_without_a_double_dash_the_command_starts_at_the_first_word():
    options, command = vcan_vm.parse_args(["--timeout", "5", "ip", "-d", "link"])
    assert options.timeout == 5.0 and command == ["ip", "-d", "link"]
    assert vcan_vm.parse_args(["true"])[0].timeout == vcan_vm.DEFAULT_TIMEOUT


@pytest.mark.parametrize("argv, words", [
    (["--", ], "no command"),
    ([], "no command"),
    (["--timeout", "0", "--", "true"], "--timeout"),
    (["--timeout", "soon", "--", "true"], "'soon'"),
    (["--cpus", "0", "--", "true"], "--cpus 0"),
    (["--mem", "64", "--", "true"], "--mem 64"),
    (["--bogus", "--", "true"], "--bogus"),
])
def test_bad_arguments_are_one_clear_line(argv, words):
    with pytest.raises(UsageError, match=words.replace("-", r"\-")):
        vcan_vm.parse_args(argv)


def test_main_turns_a_bad_argument_into_one_line_and_exit_2(capsys):
    assert vcan_vm.main(["--cpus", "0", "--", "true"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("vcan_vm: --cpus 0")


def test_run_refuses_an_empty_command_or_time_before_touching_anything():
    with pytest.raises(UsageError, match="no command"):
        vcan_vm.run([])
    with pytest.raises(UsageError, match="timeout"):
        vcan_vm.run(["true"], timeout=-1)


def test_socketcan_tests_keeps_its_options_and_hands_the_rest_to_pytest():
    options, extra = socketcan_tests.parse_args(["--timeout", "60", "--vm", "-k", "candump", "-x"])
    assert options.timeout == 60.0 and options.vm and not options.direct
    assert extra == ["-k", "candump", "-x"]
    argv = socketcan_tests.pytest_argv("/py", extra)
    assert argv == ["/py", "-m", "pytest", "-m", "socketcan", "tests/socketcan", "-k", "candump", "-x"]
    with pytest.raises(UsageError):
        socketcan_tests.parse_args(["--vm", "--direct"])


def test_links_are_looked_for_in_sysfs(tmp_path):
    (tmp_path / "vcan0").mkdir()
    assert not socketcan_tests.have_links(("vcan0", "vcan1"), tmp_path)
    (tmp_path / "vcan1").mkdir()
    assert socketcan_tests.have_links(("vcan0", "vcan1"), tmp_path)


def test_missing_programs_are_named_with_their_package_and_the_install_line(tmp_path):
    present = tmp_path / "cpio"
    present.write_text("#!/bin/sh\n")
    present.chmod(0o755)
    found = host_tools.find_tools({"cpio": "cpio"}, path=str(tmp_path))
    assert found == {"cpio": str(present)}
    with pytest.raises(MissingToolError) as info:
        host_tools.find_tools({"cpio": "cpio", "no-such-qemu-xyz": "qemu-system-x86",
                               "no-such-dump-xyz": "can-utils"}, path=str(tmp_path))
    message = str(info.value)
    assert "\n" not in message
    assert "no-such-qemu-xyz (package qemu-system-x86)" in message
    assert message.endswith("apt-get install -y qemu-system-x86 can-utils")


def _elf64(tmp_path: Path, name: str, segment_types: list[int]) -> Path:
    """A minimal little-endian ELF64 header with program headers of the given types."""
    phoff, phentsize = 64, 56
    header = bytearray(64)
    header[:4], header[4], header[5], header[6] = b"\x7fELF", 2, 1, 1
    struct.pack_into("<Q", header, 0x20, phoff)
    struct.pack_into("<HH", header, 0x36, phentsize, len(segment_types))
    body = b"".join(struct.pack("<I", t) + bytes(phentsize - 4) for t in segment_types)
    path = tmp_path / name
    path.write_bytes(bytes(header) + body)
    return path


def test_a_static_busybox_is_told_from_a_dynamic_one(tmp_path):
    PT_LOAD, PT_INTERP = 1, 3
    assert host_tools.is_static_elf(_elf64(tmp_path, "static", [PT_LOAD, PT_LOAD]))
    assert not host_tools.is_static_elf(_elf64(tmp_path, "dynamic", [PT_LOAD, PT_INTERP, PT_LOAD]))
    (tmp_path / "script").write_text("#!/bin/sh\n")
    assert not host_tools.is_static_elf(tmp_path / "script")
    with pytest.raises(MissingToolError, match="busybox-static"):
        host_tools.static_busybox(str(_elf64(tmp_path, "busybox", [PT_INTERP])))


def test_the_metapackage_names_its_versioned_kernel():
    text = "linux-image-amd64\n  Depends: linux-image-6.1.0-58-amd64\n"
    assert kernel.parse_versioned(text) == ("linux-image-6.1.0-58-amd64", "6.1.0-58-amd64")
    with pytest.raises(PrepareError, match="apt-get update"):
        kernel.parse_versioned("linux-image-amd64\n")


def test_the_cache_follows_hil_cache_and_refuses_blanks(tmp_path):
    assert prepare.cache_dir({"HIL_CACHE": str(tmp_path / "c")}) == (tmp_path / "c").resolve()
    assert prepare.cache_dir({}) == Path("~/.cache/hil-gateway/vm").expanduser().resolve()
    with pytest.raises(PrepareError, match="blanks"):
        prepare.cache_dir({"HIL_CACHE": str(tmp_path / "with space")})
