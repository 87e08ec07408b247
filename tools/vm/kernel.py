"""Debian's standard kernel, fetched once as a package file and unpacked without installing it on the host.

The `-cloud-amd64` flavour has neither CAN nor 9p; the standard `linux-image-amd64` has both as modules.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .errors import PrepareError

METAPACKAGE = "linux-image-amd64"
_VERSIONED = re.compile(r"^\s*Depends:\s*(linux-image-(\d[\w.+~-]*))\s*$", re.M)
_APT_TIMEOUT = 600.0  # downloading 70 MB on a slow mirror


@dataclass(frozen=True)
class KernelPackage:
    package: str   # linux-image-6.1.0-58-amd64
    version: str   # 6.1.0-58-amd64, the name of lib/modules/VERSION and boot/vmlinuz-VERSION
    deb: Path


@dataclass(frozen=True)
class UnpackedKernel:
    version: str
    vmlinuz: Path
    module_dir: Path  # ROOT/lib/modules/VERSION with modules.dep made by depmod


def parse_versioned(apt_cache_depends: str, meta: str = METAPACKAGE) -> tuple[str, str]:
    """(package, version) from `apt-cache depends linux-image-amd64`; the metapackage names exactly one."""
    found = _VERSIONED.findall(apt_cache_depends)
    if not found:
        raise PrepareError(f"apt-cache depends {meta} names no linux-image-VERSION package (run apt-get update?)")
    package, version = found[0]
    return package, version


def _run(argv: list[str], what: str, cwd: Path | None = None, timeout: float = 120.0) -> str:
    try:
        done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise PrepareError(f"{what}: `{' '.join(argv)}` took longer than {timeout:.0f} s") from None
    except OSError as exc:
        raise PrepareError(f"{what}: cannot run {argv[0]}: {exc}") from exc
    if done.returncode != 0:
        lines = [line for line in (done.stderr or done.stdout).splitlines()
                 if line.strip() and not line.startswith("W: ")]
        reason = lines[-1].strip() if lines else f"exit code {done.returncode}"
        raise PrepareError(f"{what}: `{' '.join(argv)}` failed: {reason}")
    return done.stdout


def resolve(tools: dict[str, str], meta: str = METAPACKAGE) -> tuple[str, str]:
    return parse_versioned(_run([tools["apt-cache"], "depends", meta], f"resolving {meta}"), meta)


def download(tools: dict[str, str], package: str, version: str, into: Path) -> KernelPackage:
    """`apt-get download` exactly the versioned package (a glob would fetch every version there is)."""
    into.mkdir(parents=True, exist_ok=True)
    existing = sorted(into.glob(f"{package}_*.deb"))
    if existing:
        return KernelPackage(package, version, existing[-1])
    with tempfile.TemporaryDirectory(prefix="download-", dir=into) as tmp:
        _run([tools["apt-get"], "download", package], f"downloading {package}", cwd=Path(tmp),
             timeout=_APT_TIMEOUT)
        debs = sorted(Path(tmp).glob(f"{package}_*.deb"))
        if not debs:
            raise PrepareError(f"downloading {package}: apt-get download left no {package}_*.deb")
        target = into / debs[-1].name
        debs[-1].replace(target)
    return KernelPackage(package, version, target)


def unpack(tools: dict[str, str], kernel: KernelPackage, root: Path) -> UnpackedKernel:
    """`dpkg -x` into root and `depmod -b` there: the package ships no modules.dep (postinst makes it)."""
    _run([tools["dpkg"], "-x", str(kernel.deb), str(root)], f"unpacking {kernel.deb.name}")
    vmlinuz = root / "boot" / f"vmlinuz-{kernel.version}"
    module_dir = _module_dir(root, kernel.version)
    if not vmlinuz.is_file():
        raise PrepareError(f"{kernel.deb.name}: has no boot/vmlinuz-{kernel.version}")
    _run([tools["depmod"], "-b", str(module_dir.parents[2]), kernel.version], f"depmod for {kernel.version}")
    return UnpackedKernel(kernel.version, vmlinuz, module_dir)


def _module_dir(root: Path, version: str) -> Path:
    for base in (root / "lib", root / "usr" / "lib"):  # merged-/usr packages keep modules under usr/lib
        if (base / "modules" / version).is_dir():
            return base / "modules" / version
    raise PrepareError(f"unpacked kernel in {root}: no lib/modules/{version}")


def remove_tree(root: Path) -> None:
    shutil.rmtree(root, ignore_errors=True)
