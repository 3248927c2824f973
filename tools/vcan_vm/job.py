"""The one command a guest runs: written by the host as a shell script on the shared root.

The guest sees the host's whole tree over 9p, so a folder under /var/tmp is the mailbox:
job.sh goes in, the exit status comes back as the file ``status``. Not /tmp, so that a guest
that hides /tmp behind a tmpfs still finds it.
"""

from __future__ import annotations

import os
import re
import secrets
import shlex
import shutil
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from tools.errors import BenchError

_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_PASS_THROUGH = ("PYTHONPATH", "TZ", "LANG", "LC_ALL")
SYSTEM_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"


@dataclass(frozen=True)
class Job:
    """A job folder on the shared root, and the markers that frame the command's console output."""

    folder: Path
    nonce: str

    @property
    def script(self) -> Path:
        return self.folder / "job.sh"

    @property
    def status_file(self) -> Path:
        return self.folder / "status"

    @property
    def start_marker(self) -> bytes:
        return marker(self.nonce, "start")

    @property
    def end_marker(self) -> bytes:
        return marker(self.nonce, "end")

    def read_status(self) -> int | None:
        """The command's exit status, or None if the guest never wrote it."""
        try:
            return int(self.status_file.read_text().strip())
        except (OSError, ValueError):
            return None

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def marker(nonce: str, what: str) -> bytes:
    """A console marker. It starts with ASCII RS (0x1e), which ordinary output never holds, so
    the filter can pass output through at once instead of holding back line ends."""
    return f"\x1e@@abs-bench-vm:{nonce}:{what}@@".encode()


def project_venv() -> Path:
    """The project's virtual environment: the running one, else ``<repo>/.venv``."""
    if sys.prefix != sys.base_prefix:
        return Path(sys.prefix)
    return Path(__file__).resolve().parents[2] / ".venv"


def guest_env(extra: Mapping[str, str] | None = None, host: Mapping[str, str] | None = None) -> dict[str, str]:
    """The command's environment: a sane root PATH led by the venv, ABS_BENCH_* from the host,
    then ``extra``. The guest reads no shell profile, so everything it needs is spelled out."""
    host = os.environ if host is None else host
    venv = project_venv()
    env = {
        "PATH": f"{venv}/bin:{SYSTEM_PATH}",
        "VIRTUAL_ENV": str(venv),
        # The host's HOME: QEMU writes with the host user's rights, whatever uid the guest has.
        "HOME": host.get("HOME", "/root"),
        "USER": "root",
        "LOGNAME": "root",
        "SHELL": "/bin/sh",
        "TERM": "dumb",  # a serial line, not a terminal
        "LANG": "C.UTF-8",
        "PYTHONDONTWRITEBYTECODE": "1",  # no root-owned __pycache__ left in the host tree
        "PYTHONUNBUFFERED": "1",  # stream output live over the console
        "ABS_BENCH_VM_GUEST": "1",  # lets a test know it runs inside the guest
    }
    for name, value in host.items():
        if name.startswith("ABS_BENCH_") or name in _PASS_THROUGH:
            env[name] = value
    env.update(extra or {})
    for name in env:
        if not _NAME_RE.match(name):
            raise BenchError(f"bad environment variable name for the guest: {name!r}")
    return env


def render_script(argv: Sequence[str], cwd: str, env: Mapping[str, str], status_file: str, nonce: str) -> str:
    """The job script: environment, markers around the command, exit status to ``status_file``."""
    q = shlex.quote
    lines = [
        "# abs-bench guest job, written by tools.vcan_vm.job; run by /bin/sh in the guest.",
        "exec </dev/null",
        *(f"export {name}={q(value)}" for name, value in sorted(env.items())),
        f"printf '\\036%s\\n' {q(f'@@abs-bench-vm:{nonce}:start@@')}",
        f"cd {q(cwd)} && {' '.join(q(a) for a in argv)}",
        "rc=$?",
        f"printf '\\036%s\\n' {q(f'@@abs-bench-vm:{nonce}:end@@')}",
        f'echo "$rc" >{q(status_file + ".tmp")} && mv -f {q(status_file + ".tmp")} {q(status_file)}',
        "",
    ]
    return "\n".join(lines)


def make_job(argv: Sequence[str], cwd: str, env: Mapping[str, str]) -> Job:
    """Write a job folder for one guest run; the caller removes it with ``Job.remove``."""
    parent = "/var/tmp" if os.access("/var/tmp", os.W_OK) else None
    folder = Path(tempfile.mkdtemp(prefix="abs-bench-vm-", dir=parent)).resolve()
    job = Job(folder, secrets.token_hex(8))
    job.script.write_text(render_script(argv, cwd, env, str(job.status_file), job.nonce))
    return job
