"""The job the VM runs: one shell script on the share that sets the environment, changes directory, runs the
command with its output going to files beside it (the serial console mixes in escape codes; files do not)."""
from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

# Passed into the VM: what decides which Python, which packages and which settings the command sees.
# The rest of the host's environment (terminals, sessions, agents) means nothing inside.
PASS_NAMES = ("PATH", "HOME", "USER", "LOGNAME", "SHELL", "LANG", "LANGUAGE", "TZ", "TERM",
              "VIRTUAL_ENV", "PYTHONPATH", "PYTHONHASHSEED", "PYTHONDONTWRITEBYTECODE", "PYTHONWARNINGS",
              "PYTHONIOENCODING", "PYTHONUTF8", "CI", "PYTEST_ADDOPTS", "TMPDIR")
PASS_PREFIXES = ("LC_", "PYENV_", "HIL_")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def guest_env(host_env: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in host_env.items()
           if _NAME.match(k) and (k in PASS_NAMES or k.startswith(PASS_PREFIXES))}
    # the host reads the output files while the command runs
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@dataclass(frozen=True)
class Job:
    argv: tuple[str, ...]
    cwd: str
    env: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class JobFiles:
    """The files of one run, in one folder on the share."""
    folder: Path

    @property
    def script(self) -> Path: return self.folder / "job.sh"
    @property
    def stdout(self) -> Path: return self.folder / "stdout"
    @property
    def stderr(self) -> Path: return self.folder / "stderr"
    @property
    def booted(self) -> Path: return self.folder / "booted"
    @property
    def rc(self) -> Path: return self.folder / "rc"
    @property
    def vm_error(self) -> Path: return self.folder / "vm-error"
    @property
    def console(self) -> Path: return self.folder / "console.log"
    @property
    def qemu_log(self) -> Path: return self.folder / "qemu.log"


def job_script(job: Job, files: JobFiles) -> str:
    """POSIX sh run by the VM's /init inside the host tree (chroot), with an empty environment."""
    q = shlex.quote
    lines = ["# job for the vcan VM, written by tools/vcan_vm.py",
             f"exec </dev/null >{q(str(files.stdout))} 2>{q(str(files.stderr))}"]
    lines += [f"export {name}={q(value)}" for name, value in sorted(job.env.items())]
    lines.append(f"cd {q(job.cwd)} || exit 125")
    lines.append("exec " + " ".join(q(a) for a in job.argv))
    return "\n".join(lines) + "\n"
