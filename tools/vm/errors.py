"""Errors of the vcan VM; every message is one line for the user."""
from __future__ import annotations


class VmError(Exception):
    """Base class: the VM could not be prepared, booted or asked to run something."""


class UsageError(VmError):
    """Bad arguments or options (timeout, cpus, memory, command)."""


class MissingToolError(VmError):
    """A host program the VM needs is not installed; the message names its Debian package."""


class PrepareError(VmError):
    """The kernel, its modules or the initramfs could not be prepared."""


class VmBootError(VmError):
    """The VM stopped before the command finished (kernel, init or share failed)."""


class VmTimeout(VmError):
    """The time limit ran out; qemu was killed. Carries whatever the command had written so far."""

    def __init__(self, message: str, stdout: str = "", stderr: str = "", boot_seconds: float | None = None):
        super().__init__(message)
        self.stdout = stdout
        self.stderr = stderr
        self.boot_seconds = boot_seconds
