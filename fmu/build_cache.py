"""Building the servo FMU from its C sources with fmpy's CMake template, into a content-keyed cache.

The cache folder is ``$HIL_CACHE`` (default ``~/.cache/hil-gateway``); the FMU lands in ``fmu/`` there as
``servo_drive-<hash>.fmu``, the hash covering the sources, fmpy's version (its headers and CMake template go
into the binary) and the platform. A changed source gives a new hash and so a new build. Two processes that
build at once serialise on a lock file, and each build goes to a temporary folder first and is renamed into
place, so no one ever sees half a file.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import fmpy
from fmpy.build import create_cmake_settings

from .errors import FmuBuildError

MODEL_IDENTIFIER = "servo_drive"
SOURCE_DIR = Path(__file__).with_name("src")
SOURCE_FILES = ("modelDescription.xml", "model.h", "model.c", "fmi2_glue.c")


def cache_dir() -> Path:
    """The cache root: ``$HIL_CACHE`` or ``~/.cache/hil-gateway``."""
    return Path(os.environ.get("HIL_CACHE") or Path.home() / ".cache" / "hil-gateway").expanduser()


def source_digest(sources: Path = SOURCE_DIR) -> str:
    """The hash a build is keyed by (hex)."""
    h = hashlib.sha256()
    h.update(f"fmpy {fmpy.__version__} {fmpy.platform}\n".encode())
    for name in SOURCE_FILES:
        data = _read_source(sources, name)
        h.update(f"{name} {len(data)}\n".encode())
        h.update(data)
    return h.hexdigest()


def build(force: bool = False, *, sources: Path | str | None = None) -> Path:
    """Build the FMU (unless the cache already holds this version) and return the path of the ``.fmu``.

    ``force`` rebuilds even when the cached file exists. ``sources`` is the folder holding
    ``modelDescription.xml``, ``model.h``, ``model.c`` and ``fmi2_glue.c`` (default: the package's ``src``).
    """
    src = Path(sources) if sources is not None else SOURCE_DIR
    key = source_digest(src)[:20]
    root = cache_dir() / "fmu"
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FmuBuildError(f"cannot create the FMU cache folder {root}: {e.strerror}") from None
    target = root / f"{MODEL_IDENTIFIER}-{key}.fmu"
    if target.is_file() and not force:
        return target
    with _locked(root / f"{MODEL_IDENTIFIER}-{key}.lock"):
        if target.is_file() and not force:  # built by another process while we waited
            return target
        _build_into(src, target, root / f"{MODEL_IDENTIFIER}-{key}.log")
    return target


def _read_source(sources: Path, name: str) -> bytes:
    try:
        return (sources / name).read_bytes()
    except OSError as e:
        raise FmuBuildError(f"FMU source {sources / name}: {e.strerror}") from None


@contextlib.contextmanager
def _locked(path: Path):
    with open(path, "a+b") as f:
        try:
            import fcntl
        except ImportError:  # no flock (Windows): the rename below still keeps the cache consistent
            yield
            return
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def _cmake() -> str:
    exe = shutil.which("cmake")
    if not exe:
        raise FmuBuildError("building the servo FMU needs cmake on PATH (pip install cmake, or apt-get install cmake)")
    return exe


def _build_into(src: Path, target: Path, log_path: Path) -> None:
    cmake = _cmake()
    template = Path(fmpy.__file__).with_name("c-code")
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        unzip = Path(tmp) / "fmu"
        (unzip / "sources").mkdir(parents=True)
        shutil.copyfile(src / "modelDescription.xml", unzip / "modelDescription.xml")
        for name in SOURCE_FILES[1:]:
            shutil.copyfile(src / name, unzip / "sources" / name)
        build_dir = Path(tmp) / "cmake"
        build_dir.mkdir()
        try:
            create_cmake_settings(unzip, build_dir, configuration="Release")
        except Exception as e:  # fmpy raises plain Exception on a bad modelDescription
            raise FmuBuildError(f"{src / 'modelDescription.xml'}: {str(e).splitlines()[0]}") from None
        with open(log_path, "wb") as log:
            for step in ([cmake, "-S", str(template), "-B", str(build_dir)],
                         [cmake, "--build", str(build_dir), "--target", "install", "--config", "Release"]):
                log.write(("$ " + " ".join(step) + "\n").encode())
                log.flush()
                done = subprocess.run(step, stdout=log, stderr=subprocess.STDOUT)
                if done.returncode != 0:
                    raise FmuBuildError(f"building the servo FMU failed: {Path(step[0]).name} exited with "
                                        f"{done.returncode} (log: {log_path})")
        binary = unzip / "binaries" / fmpy.platform / (MODEL_IDENTIFIER + fmpy.sharedLibraryExtension)
        if not binary.is_file():
            raise FmuBuildError(f"building the servo FMU produced no {binary.name} (log: {log_path})")
        packed = Path(tmp) / "packed.fmu"
        with zipfile.ZipFile(packed, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(unzip.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(unzip).as_posix())
        os.replace(packed, target)
