"""Host programs the VM needs, and the Debian package each comes from."""
from __future__ import annotations

import os
import shutil
import struct
from pathlib import Path

from .errors import MissingToolError

# program -> Debian package (the CI installs the packages; the apt-get line is printed when one is missing)
VM_TOOLS = {
    "qemu-system-x86_64": "qemu-system-x86",
    "busybox": "busybox-static",
    "cpio": "cpio",
    "depmod": "kmod",
    "apt-get": "apt",
    "apt-cache": "apt",
    "dpkg": "dpkg",
}
CAN_TOOLS = {"cansend": "can-utils", "candump": "can-utils"}

# root's sbin directories are not on every user's PATH (depmod lives there)
_EXTRA_DIRS = ("/usr/sbin", "/sbin")

_PT_INTERP = 3


def find_tools(tools: dict[str, str], path: str | None = None) -> dict[str, str]:
    """Absolute path of each program; MissingToolError naming every missing one and its package."""
    search = os.pathsep.join([path if path is not None else os.environ.get("PATH", ""), *_EXTRA_DIRS])
    found, missing = {}, []
    for program, package in tools.items():
        where = shutil.which(program, path=search)
        if where is None:
            missing.append((program, package))
        else:
            found[program] = where
    if missing:
        raise MissingToolError(_missing_message(missing))
    return found


def _missing_message(missing: list[tuple[str, str]]) -> str:
    names = ", ".join(f"{program} (package {package})" for program, package in missing)
    packages = " ".join(dict.fromkeys(package for _, package in missing))
    return f"missing host programs: {names}; install with: apt-get install -y {packages}"


def is_static_elf(path: str | Path) -> bool:
    """True for an ELF executable without a program interpreter (it runs alone inside the initramfs)."""
    with open(path, "rb") as f:
        head = f.read(64)
        if len(head) < 64 or head[:4] != b"\x7fELF":
            return False
        little = head[5] == 1
        is64 = head[4] == 2
        order = "<" if little else ">"
        if is64:
            phoff, = struct.unpack_from(order + "Q", head, 0x20)
            phentsize, phnum = struct.unpack_from(order + "HH", head, 0x36)
        else:
            phoff, = struct.unpack_from(order + "I", head, 0x1C)
            phentsize, phnum = struct.unpack_from(order + "HH", head, 0x2A)
        for i in range(phnum):
            f.seek(phoff + i * phentsize)
            p_type, = struct.unpack(order + "I", f.read(4))
            if p_type == _PT_INTERP:
                return False
    return True


def static_busybox(path: str) -> str:
    """The busybox to put in the initramfs; a dynamically linked one cannot run there."""
    real = os.path.realpath(path)
    if not is_static_elf(real):
        raise MissingToolError(f"{path} is a dynamically linked busybox; the initramfs needs a static one: "
                               "apt-get install -y busybox-static")
    return real
