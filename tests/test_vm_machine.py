"""The job script and one boot's bookkeeping, with a stand-in for qemu that acts as the VM's /init would."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from vm import initramfs  # noqa: E402
from vm.errors import VmBootError, VmTimeout  # noqa: E402
from vm.job import Job, JobFiles, guest_env, job_script  # noqa: E402
from vm.machine import boot  # noqa: E402


def test_the_job_runs_in_its_directory_with_its_environment_and_arguments_as_given(tmp_path):
    files = JobFiles(tmp_path / "run")
    files.folder.mkdir()
    work = tmp_path / "work dir"
    work.mkdir()
    argv = (sys.executable, "-c",
            "import os, sys, json; print(json.dumps([os.getcwd(), os.environ.get('X'), sys.argv[1:],"
            " sorted(k for k in os.environ if k not in ('PWD', 'OLDPWD', 'SHLVL', '_', 'LC_CTYPE'))])); sys.exit(7)",
            "a b", "it's", "$HOME", "")
    env = {"X": "quote ' and \"dollar\" $PATH", "PATH": "/usr/bin:/bin"}
    files.script.write_text(job_script(Job(argv, str(work), env), files))
    # as the VM's /init runs it: an empty environment, plain sh (sh adds PWD, OLDPWD; Python LC_CTYPE)
    done = subprocess.run(["env", "-i", "/bin/sh", str(files.script)], capture_output=True, text=True)
    assert done.returncode == 7
    assert done.stdout == "" and done.stderr == ""  # the job's output goes to its files
    cwd, x, args, names = json.loads(files.stdout.read_text())
    assert cwd == str(work) and x == env["X"] and args == list(argv[3:])
    assert names == ["PATH", "X"]


def test_a_job_whose_directory_is_gone_exits_125(tmp_path):
    files = JobFiles(tmp_path)
    files.script.write_text(job_script(Job(("true",), str(tmp_path / "gone"), {}), files))
    assert subprocess.run(["/bin/sh", str(files.script)]).returncode == 125
    assert "gone" in files.stderr.read_text()


def test_the_guest_gets_what_picks_python_and_its_packages_not_the_rest():
    host = {"PATH": "/venv/bin:/usr/bin", "HOME": "/root", "VIRTUAL_ENV": "/venv", "PYTHONPATH": "/src",
            "PYENV_VERSION": "3.11.7", "HIL_CACHE": "/c", "LC_ALL": "C.UTF-8", "CI": "true",
            "SSH_AUTH_SOCK": "/tmp/agent", "DISPLAY": ":0", "TMUX": "x", "BASH_FUNC_f%%": "() { :; }"}
    env = guest_env(host)
    assert env == {"PATH": "/venv/bin:/usr/bin", "HOME": "/root", "VIRTUAL_ENV": "/venv", "PYTHONPATH": "/src",
                   "PYENV_VERSION": "3.11.7", "HIL_CACHE": "/c", "LC_ALL": "C.UTF-8", "CI": "true",
                   "PYTHONUNBUFFERED": "1"}


# A stand-in for qemu: finds the job on the -append line like /init does, then behaves as told.
FAKE_QEMU = textwrap.dedent("""\
    import os, subprocess, sys, time
    append = sys.argv[sys.argv.index("-append") + 1]
    job = [w.split("=", 1)[1] for w in append.split() if w.startswith("{param}=")][0]
    run = os.path.dirname(job)
    mode = os.environ["FAKE_MODE"]
    if mode == "hang":
        time.sleep(60)
    if mode == "init-fails":
        open(os.path.join(run, "vm-error"), "w").write("insmod vcan.ko failed\\n")
        sys.exit(0)
    open(os.path.join(run, "booted"), "w").write("booted\\n")
    if mode == "job-hangs":
        time.sleep(60)
    if mode == "vanishes":
        sys.exit(0)
    rc = subprocess.run(["env", "-i", "/bin/sh", job]).returncode
    open(os.path.join(run, "rc"), "w").write(f"{{rc}}\\n")
    """).format(param=initramfs.JOB_PARAM)


@pytest.fixture
def fake_vm(tmp_path, monkeypatch):
    script = tmp_path / "fake_qemu.py"
    script.write_text(FAKE_QEMU)
    cmd = "echo out-line; echo err-line >&2; exit 3"
    runs = iter(range(100))

    def start(mode: str, timeout: float = 60.0, stream: bool = False):
        files = JobFiles(tmp_path / f"run{next(runs)}")  # a fresh folder for each boot, as vcan_vm.run makes
        files.folder.mkdir()
        job = Job(("/bin/sh", "-c", cmd), str(tmp_path), {"PATH": "/usr/bin:/bin"})
        files.script.write_text(job_script(job, files))
        argv = [sys.executable, str(script), "-append", f"console=ttyS0 {initramfs.JOB_PARAM}={files.script}"]
        monkeypatch.setenv("FAKE_MODE", mode)
        return boot(argv, files, timeout, stream)
    return start


def test_the_exit_code_is_the_commands_and_the_output_is_streamed(fake_vm, capfd):
    outcome = fake_vm("runs", stream=True)
    assert outcome.returncode == 3
    assert outcome.boot_seconds >= 0
    captured = capfd.readouterr()
    assert captured.out == "out-line\n" and captured.err == "err-line\n"


def test_a_vm_that_stops_without_an_exit_code_says_why(fake_vm):
    with pytest.raises(VmBootError, match="inside the VM: insmod vcan.ko failed"):
        fake_vm("init-fails")
    with pytest.raises(VmBootError, match="after booting without an exit code"):
        fake_vm("vanishes")


def test_a_timeout_kills_the_vm_and_says_how_far_it_got(fake_vm):
    with pytest.raises(VmTimeout, match="before the VM had booted") as before:
        fake_vm("hang", timeout=1.0)
    assert before.value.boot_seconds is None
    with pytest.raises(VmTimeout, match=r"boot \d+\.\d s, then the command") as during:
        fake_vm("job-hangs", timeout=1.0)
    assert during.value.boot_seconds is not None
