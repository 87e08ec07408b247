"""Which kernel modules the VM loads, in which order, computed from the kernel's own modules.dep."""
from __future__ import annotations

import gzip
import lzma
import subprocess
from dataclasses import dataclass
from pathlib import Path

from .errors import PrepareError

# What the VM needs: the PCI transport for the 9p share, the share itself, raw and broadcast-manager CAN
# sockets (python-can's send_periodic uses BCM), and vcan. Their dependencies come from modules.dep.
WANTED = ("virtio_pci", "9pnet_virtio", "9p", "can_raw", "can_bcm", "vcan")

# Seen to work with Debian 12's 6.1 kernel; used only where modules.dep is missing or cannot be read.
FALLBACK_ORDER = ("virtio_ring", "virtio", "virtio_pci_legacy_dev", "virtio_pci_modern_dev", "virtio_pci",
                  "netfs", "fscache", "9pnet", "9pnet_virtio", "9p", "can", "can_raw", "can_bcm", "can_dev",
                  "vcan")

_SUFFIXES = (".ko.xz", ".ko.gz", ".ko.zst", ".ko")


class ModuleError(PrepareError):
    """A wanted module is unknown, or modules.dep is inconsistent."""


def normalise(name: str) -> str:
    """Module names treat '-' and '_' alike (can-raw is can_raw)."""
    return name.replace("-", "_")


def module_name(path: str) -> str:
    """'kernel/net/can/can-raw.ko.xz' -> 'can_raw'."""
    base = path.rsplit("/", 1)[-1]
    for suffix in _SUFFIXES:
        if base.endswith(suffix):
            return normalise(base[: -len(suffix)])
    raise ModuleError(f"modules.dep: {path!r} is not a kernel module file (.ko, .ko.xz, .ko.gz, .ko.zst)")


@dataclass(frozen=True)
class ModuleDeps:
    """modules.dep read: where each module's file is (relative to lib/modules/VERSION) and what it needs;
    builtin names what this kernel has compiled in (modules.builtin), which needs no insmod."""
    files: dict[str, str]
    deps: dict[str, tuple[str, ...]]
    builtin: frozenset[str] = frozenset()


def parse_modules_dep(text: str, source: str = "modules.dep", builtin_text: str = "") -> ModuleDeps:
    files: dict[str, str] = {}
    deps: dict[str, tuple[str, ...]] = {}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        head, sep, tail = line.partition(":")
        if not sep:
            raise ModuleError(f"{source} line {number}: expected 'MODULE.ko: DEPENDENCIES', got {line.strip()!r}")
        name = module_name(head.strip())
        files[name] = head.strip()
        deps[name] = tuple(module_name(d) for d in tail.split())
    if not files:
        raise ModuleError(f"{source}: no modules listed")
    builtin = frozenset(module_name(line.strip()) for line in builtin_text.splitlines() if line.strip())
    return ModuleDeps(files, deps, builtin)


def load_order(table: ModuleDeps, wanted: tuple[str, ...] = WANTED) -> list[str]:
    """Every wanted module and what it needs, each after its dependencies.

    modules.dep lists a module's dependencies with the deepest last (modprobe inserts them from the end),
    so they are visited in reverse: virtio_ring comes before virtio, or insmod fails on unknown symbols.
    """
    order: list[str] = []
    done: set[str] = set()
    active: list[str] = []

    def visit(name: str, needed_by: str | None) -> None:
        if name in done or (name in table.builtin and name not in table.files):
            return
        if name in active:
            raise ModuleError(f"modules.dep: dependency cycle {' -> '.join(active + [name])}")
        if name not in table.files:
            where = f" (needed by {needed_by})" if needed_by else ""
            raise ModuleError(f"modules.dep: no module {name!r}{where}; this kernel may lack it")
        active.append(name)
        for dep in reversed(table.deps[name]):
            visit(dep, name)
        active.pop()
        done.add(name)
        order.append(name)

    for name in wanted:
        visit(normalise(name), None)
    return order


def resolve(module_dir: Path, wanted: tuple[str, ...] = WANTED) -> list[tuple[str, Path]]:
    """(name, file) of each module to insert, in order, for an unpacked lib/modules/VERSION directory."""
    dep_file, builtin_file = module_dir / "modules.dep", module_dir / "modules.builtin"
    try:
        builtin = builtin_file.read_text() if builtin_file.exists() else ""
        table = parse_modules_dep(dep_file.read_text(), str(dep_file), builtin)
    except (OSError, ModuleError):
        table = None
    if table is not None:
        return [(name, module_dir / table.files[name]) for name in load_order(table, wanted)]
    return _fallback(module_dir)


def _fallback(module_dir: Path) -> list[tuple[str, Path]]:
    found: dict[str, Path] = {}
    for suffix in _SUFFIXES:
        for path in module_dir.rglob(f"*{suffix}"):
            found.setdefault(module_name(path.name), path)
    missing = [name for name in FALLBACK_ORDER if name not in found]
    if missing:
        raise ModuleError(f"{module_dir}: no modules.dep, and modules {', '.join(missing)} are not there")
    return [(name, found[name]) for name in FALLBACK_ORDER]


def read_module(path: Path) -> bytes:
    """The uncompressed .ko, so that busybox insmod needs no decompressor."""
    name = path.name
    if name.endswith(".ko.xz"):
        return lzma.decompress(path.read_bytes())
    if name.endswith(".ko.gz"):
        return gzip.decompress(path.read_bytes())
    if name.endswith(".ko.zst"):
        try:
            return subprocess.run(["zstd", "-dc", str(path)], check=True, capture_output=True).stdout
        except (OSError, subprocess.CalledProcessError) as exc:
            raise ModuleError(f"{path}: cannot decompress a .zst module (install zstd): {exc}") from exc
    return path.read_bytes()
