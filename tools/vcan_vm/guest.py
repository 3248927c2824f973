"""Boot the QEMU guest on the cached kernel and initramfs, run one command, return its status."""

from __future__ import annotations

import ctypes
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from tools.errors import BenchError

from . import initramfs
from . import kernel as kernels
from .bootimage import boot_image
from .cache import cache_dir, locked
from .console import ConsoleFilter
from .initscript import JOB_PARAM
from .job import Job, guest_env, make_job
from .prereqs import available

TIMEOUT_STATUS = 124  # what timeout(1) returns
VERBOSE_ENV = "ABS_BENCH_VM_VERBOSE"  # =1: show the boot log and the kernel's messages


def qemu_command(kernel_image: Path, initrd: Path, job_script: Path, *, verbose: bool = False) -> list[str]:
    """The QEMU line that works without KVM: TCG, no network, the host's / shared over 9p.

    ``kernel_image`` is a bzImage or a PVH-bootable vmlinux (see ``bootimage``).

    ``-cpu max`` (not the default qemu64) because numpy wheels need SSE4.2/AVX2 and TCG has them.
    """
    noise = "loglevel=7" if verbose else "quiet loglevel=1"  # 1: kernel panics only
    return [
        "qemu-system-x86_64", "-accel", "tcg,thread=multi", "-cpu", "max", "-smp", "2", "-m", "2048",
        "-nographic", "-no-reboot", "-nic", "none",
        "-kernel", str(kernel_image), "-initrd", str(initrd),
        "-append", f"console=ttyS0 panic=-1 {noise} {JOB_PARAM}={job_script}",
        "-virtfs", "local,path=/,mount_tag=hostroot,security_model=passthrough,multidevs=remap,id=hostroot",
    ]


@dataclass(frozen=True)
class Outcome:
    """How the QEMU process ended: its exit status, or timed out (killed)."""

    returncode: int | None
    timed_out: bool


def run_qemu(argv: Sequence[str], console: ConsoleFilter, timeout_s: float) -> Outcome:
    """Run QEMU, feeding its console to ``console``; kill it after ``timeout_s`` or on Ctrl-C."""
    proc = subprocess.Popen(
        list(argv), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        # Own session: a terminal's Ctrl-C reaches only us, and we stop QEMU ourselves.
        start_new_session=True, preexec_fn=_die_with_parent,
    )
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    fd = proc.stdout.fileno()
    try:
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    _stop(proc)
                    return Outcome(None, True)
                if not sel.select(remaining):
                    continue
                data = os.read(fd, 65536)
                if not data:
                    break
                console.feed(data)
        console.finish()
        try:
            return Outcome(proc.wait(timeout=max(1.0, deadline - time.monotonic())), False)
        except subprocess.TimeoutExpired:
            _stop(proc)
            return Outcome(None, True)
    except BaseException:  # KeyboardInterrupt above all: never leave QEMU behind
        _stop(proc)
        raise
    finally:
        proc.stdout.close()


def run_in_guest(
    argv: list[str],
    *,
    timeout_s: float = 600,
    cwd: str | None = None,
    env: dict[str, str] | None = None,
) -> int:
    """Run ``argv`` as root in a QEMU guest with real SocketCAN and vcan0 up; return its status.

    The guest sees the host's whole file tree; the command runs in ``cwd`` (default: the
    current folder) with a clean environment (see ``job.guest_env``) plus ``env``. Its output
    streams to stdout. The first call downloads the Debian kernel and builds the initramfs;
    ``timeout_s`` bounds the guest run only. On timeout QEMU is killed and 124 returned.
    Raises ``BenchError`` (one line) for bad arguments, a missing tool, or a guest that failed
    to start the command.
    """
    argv = _check_argv(argv)
    if not timeout_s > 0:
        raise BenchError(f"timeout must be positive, not {timeout_s}")
    workdir = os.path.abspath(cwd or os.getcwd())
    if not os.path.isdir(workdir):
        raise BenchError(f"no such folder for the guest command: {workdir}")
    job_env = guest_env(env)
    ok, why = available()
    if not ok:
        raise BenchError(why)

    cache = cache_dir()
    with locked(cache):
        kernel = kernels.fetch(cache)
        initrd = initramfs.ensure(kernel, cache)
        image = boot_image(kernel)

    verbose = os.environ.get(VERBOSE_ENV, "") not in ("", "0")
    job = make_job(argv, workdir, job_env)
    try:
        console = ConsoleFilter(job.start_marker, job.end_marker, _stdout_writer(), verbose=verbose)
        outcome = run_qemu(qemu_command(image, initrd, job.script, verbose=verbose), console, timeout_s)
        if outcome.timed_out:
            print(f"vcan vm: error: timed out after {timeout_s:g} s; QEMU killed", file=sys.stderr)
            return TIMEOUT_STATUS
        status = job.read_status()
        if status is None:
            raise BenchError(_why_no_status(console, outcome))
        return status
    finally:
        job.remove()


def _check_argv(argv: object) -> list[str]:
    if isinstance(argv, str) or not isinstance(argv, (list, tuple)):
        raise BenchError("the guest command must be a list of arguments, e.g. ['candump', 'vcan0']")
    if not argv:
        raise BenchError("no command given for the guest")
    if not all(isinstance(a, str) for a in argv):
        raise BenchError("every argument of the guest command must be a string")
    return list(argv)


def _why_no_status(console: ConsoleFilter, outcome: Outcome) -> str:
    last = console.tail[-1] if console.tail else "no console output"
    hint = f" (set {VERBOSE_ENV}=1 to see the boot log)"
    if console.failure:
        return f"guest setup failed: {console.failure}"
    if not console.started:
        return f"QEMU exited with status {outcome.returncode} before the command started: {last}{hint}"
    return f"the guest stopped before the command finished: {last}{hint}"


def _stdout_writer() -> Callable[[bytes], None]:
    """Write raw bytes to stdout now, through its binary buffer when there is one."""
    stream = sys.stdout
    binary = getattr(stream, "buffer", None)

    def write(data: bytes) -> None:
        if binary is not None:
            stream.flush()
            binary.write(data)
            binary.flush()
        else:
            stream.write(data.decode("utf-8", "replace"))
            stream.flush()

    return write


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM, then SIGKILL if QEMU lingers; always reaped."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _die_with_parent() -> None:
    """In the child: have the kernel kill QEMU if this Python process dies (PR_SET_PDEATHSIG)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


__all__ = ["Job", "Outcome", "qemu_command", "run_in_guest", "run_qemu"]
