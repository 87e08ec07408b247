"""Everything the VM boots from, made on first use and cached (HIL_CACHE, default ~/.cache/hil-gateway/vm).

Layout: kernel/ holds the downloaded .deb and `current` (which versioned package it is); boot/VERSION-KEY/
holds vmlinuz and initrd.gz, KEY covering whatever shapes the initramfs (busybox, module list, /init code),
so a change there rebuilds it; runs/ holds one folder per job while it runs.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from . import initramfs, kernel, modules
from .errors import PrepareError
from .machine import BootFiles

DEFAULT_CACHE = Path("~/.cache/hil-gateway/vm")


def cache_dir(env: dict[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    path = Path(env.get("HIL_CACHE") or DEFAULT_CACHE).expanduser().resolve()
    if any(c.isspace() for c in str(path)):
        # the job's path goes on the kernel command line, where a blank ends it
        raise PrepareError(f"HIL_CACHE {str(path)!r}: the VM cache path must not contain blanks")
    return path


@contextmanager
def _locked(cache: Path):
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)  # two first runs at once must not both download and build
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _current_kernel(cache: Path, tools: dict[str, str]) -> tuple[str, str]:
    """The versioned package chosen on first use; kept so later runs need neither apt nor the network."""
    current = cache / "kernel" / "current"
    if current.exists():
        words = current.read_text().split()
        if len(words) == 2:
            return words[0], words[1]
    package, version = kernel.resolve(tools)
    current.parent.mkdir(parents=True, exist_ok=True)
    current.write_text(f"{package} {version}\n")
    return package, version


def boot_key(version: str, busybox: str, spec_fields: tuple) -> str:
    h = hashlib.sha256()
    h.update(version.encode())
    h.update(repr(spec_fields).encode())
    h.update(Path(busybox).read_bytes())
    for source in (initramfs.__file__, modules.__file__):
        h.update(Path(source).read_bytes())
    return h.hexdigest()[:12]


def prepare(tools: dict[str, str], busybox: str, channels: tuple[str, ...], cache: Path) -> BootFiles:
    with _locked(cache):
        package, version = _current_kernel(cache, tools)
        key = boot_key(version, busybox, (modules.WANTED, channels))
        boot_dir = cache / "boot" / f"{version}-{key}"
        files = BootFiles(boot_dir / "vmlinuz", boot_dir / "initrd.gz")
        if files.vmlinuz.exists() and files.initrd.exists():
            return files
        deb = kernel.download(tools, package, version, cache / "kernel")
        _build(tools, busybox, channels, deb, boot_dir)
        for old in (cache / "boot").iterdir():
            if old != boot_dir:
                shutil.rmtree(old, ignore_errors=True)
        return files


def _build(tools, busybox: str, channels: tuple[str, ...], deb: kernel.KernelPackage, boot_dir: Path) -> None:
    boot_dir.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="unpack-", dir=boot_dir.parent) as tmp:
        unpacked = kernel.unpack(tools, deb, Path(tmp) / "root")
        chosen = modules.resolve(unpacked.module_dir)
        spec = initramfs.InitSpec(modules=tuple(name for name, _ in chosen), channels=channels)
        staging = Path(tmp) / "boot"
        staging.mkdir()
        shutil.copyfile(unpacked.vmlinuz, staging / "vmlinuz")
        initramfs.build(staging / "initrd.gz", busybox, [(n, modules.read_module(p)) for n, p in chosen],
                        initramfs.init_script(spec), tools["cpio"])
        (staging / "modules.txt").write_text("\n".join(spec.modules) + "\n")
        if boot_dir.exists():
            shutil.rmtree(boot_dir)
        staging.rename(boot_dir)
