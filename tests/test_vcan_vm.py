"""tools.vcan_vm and ``abs-bench vcan``: the pure parts fast, plus one slow real boot."""

from __future__ import annotations

import argparse
import gzip
import lzma
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools import vcan_vm
from tools.cli import vcan as vcan_cmd
from tools.errors import BenchError
from tools.vcan_vm import bootimage, guest, host, initramfs, initscript, job, kernel, modules, prereqs
from tools.vcan_vm.console import ConsoleFilter

BOOKWORM_DEPENDS = """linux-image-amd64
  Depends: linux-image-6.1.0-58-amd64
"""

MODULES_DEP = """\
kernel/drivers/virtio/virtio_ring.ko:
kernel/drivers/virtio/virtio.ko: kernel/drivers/virtio/virtio_ring.ko
kernel/drivers/virtio/virtio_pci_legacy_dev.ko:
kernel/drivers/virtio/virtio_pci_modern_dev.ko:
kernel/drivers/virtio/virtio_pci.ko: kernel/drivers/virtio/virtio_pci_legacy_dev.ko \
kernel/drivers/virtio/virtio_pci_modern_dev.ko kernel/drivers/virtio/virtio.ko kernel/drivers/virtio/virtio_ring.ko
kernel/fs/netfs/netfs.ko:
kernel/fs/fscache/fscache.ko: kernel/fs/netfs/netfs.ko
kernel/net/9p/9pnet.ko:
kernel/fs/9p/9p.ko: kernel/net/9p/9pnet.ko kernel/fs/fscache/fscache.ko kernel/fs/netfs/netfs.ko
kernel/net/can/can.ko:
kernel/net/can/can-raw.ko.xz: kernel/net/can/can.ko
kernel/drivers/net/can/dev/can-dev.ko:
kernel/drivers/net/can/vcan.ko: kernel/drivers/net/can/dev/can-dev.ko
""".replace("\\\n", "")


# --- kernel version lookup -------------------------------------------------------------------

@pytest.mark.parametrize(
    ("text", "release"),
    [
        (BOOKWORM_DEPENDS, "6.1.0-58-amd64"),
        ("linux-image-amd64\n  Depends: linux-image-6.12.43+deb13-amd64\n", "6.12.43+deb13-amd64"),
        ("linux-image-amd64\n |Depends: linux-image-6.1.0-9-amd64\n", "6.1.0-9-amd64"),
        ("linux-image-amd64\n  Depends: linux-image-6.1.0-58-amd64-unsigned\n", None),
        ("linux-image-amd64\n  Depends: <linux-image-6.1.0-58-amd64>\n", None),
        ("", None),
    ],
)
def test_parse_depends(text: str, release: str | None) -> None:
    assert kernel.parse_depends(text) == release


@pytest.mark.parametrize(("rc", "out"), [(0, ""), (100, "")])
def test_lookup_without_apt_lists_asks_for_update(monkeypatch: pytest.MonkeyPatch, rc: int, out: str) -> None:
    done = subprocess.CompletedProcess([], rc, stdout=out, stderr="E: No packages found")
    monkeypatch.setattr(kernel.subprocess, "run", lambda *a, **k: done)
    with pytest.raises(BenchError, match=r"apt-get update"):
        kernel.lookup_release()


def test_lookup_is_remembered_until_apt_lists_change(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    calls = []
    stamp = [[1, 2, 3, 4]]
    monkeypatch.setattr(kernel, "_ask_apt_cache", lambda: calls.append(1) or "6.1.0-58-amd64")
    monkeypatch.setattr(kernel, "_apt_stamp", lambda: stamp[0])
    assert kernel.lookup_release(tmp_path) == "6.1.0-58-amd64"
    assert kernel.lookup_release(tmp_path) == "6.1.0-58-amd64"
    assert len(calls) == 1
    stamp[0] = [9, 2, 3, 4]  # apt-get update ran
    kernel.lookup_release(tmp_path)
    assert len(calls) == 2


def _fake_kernel(cache: Path, release: str) -> kernel.Kernel:
    k = kernel.Kernel(release, cache / f"kernel-{release}")
    k.vmlinuz.parent.mkdir(parents=True)
    k.vmlinuz.write_bytes(b"bzImage")
    return k


def test_fetch_uses_the_cached_kernel(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    cached = _fake_kernel(tmp_path, "6.1.0-58-amd64")
    monkeypatch.setattr(kernel, "lookup_release", lambda cache: "6.1.0-58-amd64")
    monkeypatch.setattr(kernel, "_download_and_unpack", lambda *a: pytest.fail("must not download"))
    assert kernel.fetch(tmp_path) == cached


def test_fetch_falls_back_to_a_cached_kernel_offline(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def no_apt(cache: Path) -> str:
        raise BenchError("apt-cache finds no linux-image-amd64 package; run `sudo apt-get update` first")

    monkeypatch.setattr(kernel, "lookup_release", no_apt)
    with pytest.raises(BenchError, match="apt-get update"):
        kernel.fetch(tmp_path)
    cached = _fake_kernel(tmp_path, "6.1.0-57-amd64")
    assert kernel.fetch(tmp_path) == cached


def test_cache_dir_follows_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(vcan_vm.CACHE_ENV, str(tmp_path / "c"))
    assert vcan_vm.cache_dir() == (tmp_path / "c").resolve()
    assert (tmp_path / "c").is_dir()


# --- modules -----------------------------------------------------------------------------------

def test_resolve_puts_dependencies_first_once() -> None:
    deps = modules.parse_modules_dep(MODULES_DEP)
    order = [modules.module_name(p) for p in modules.resolve(["virtio_pci", "9p", "can-raw", "vcan"], deps)]
    assert order == [
        "virtio_ring", "virtio", "virtio_pci_modern_dev", "virtio_pci_legacy_dev", "virtio_pci",
        "netfs", "fscache", "9pnet", "9p", "can", "can_raw", "can_dev", "vcan",
    ]


def test_resolve_default_list_against_sample() -> None:
    deps = modules.parse_modules_dep(MODULES_DEP)
    order = modules.resolve(["virtio_ring", "virtio", "vcan", "can_dev"], deps)
    assert len(order) == len(set(order)) == 4
    assert order.index("kernel/drivers/net/can/dev/can-dev.ko") < order.index("kernel/drivers/net/can/vcan.ko")


def test_resolve_skips_builtins_and_rejects_unknown() -> None:
    deps = modules.parse_modules_dep(MODULES_DEP)
    assert modules.resolve(["virtio", "can"], deps, builtin=["kernel/drivers/virtio/virtio.ko"]) == [
        "kernel/net/can/can.ko"
    ]
    with pytest.raises(BenchError, match="no module nosuch"):
        modules.resolve(["nosuch"], deps)


@pytest.mark.parametrize("suffix", [".ko", ".ko.xz", ".ko.gz"])
def test_copy_module_decompresses(tmp_path: Path, suffix: str) -> None:
    body = b"\x7fELF fake module"
    packed = {".ko": body, ".ko.xz": lzma.compress(body), ".ko.gz": gzip.compress(body)}[suffix]
    src = tmp_path / f"can-raw{suffix}"
    src.write_bytes(packed)
    out = tmp_path / "out"
    out.mkdir()
    assert modules.copy_module(src, out) == "can-raw"
    assert (out / "can-raw.ko").read_bytes() == body


# --- initramfs cache key and /init ---------------------------------------------------------------

def test_cache_key_changes_with_module_list_and_kernel() -> None:
    base = initramfs.cache_key("6.1.0-58-amd64", modules.DEFAULT_MODULES, "bb")
    assert base == initramfs.cache_key("6.1.0-58-amd64", list(modules.DEFAULT_MODULES), "bb")
    assert base != initramfs.cache_key("6.1.0-58-amd64", modules.DEFAULT_MODULES[:-1], "bb")
    assert base != initramfs.cache_key("6.1.0-58-amd64", (*modules.DEFAULT_MODULES, "can-isotp"), "bb")
    assert base != initramfs.cache_key("6.1.0-59-amd64", modules.DEFAULT_MODULES, "bb")
    assert base != initramfs.cache_key("6.1.0-58-amd64", modules.DEFAULT_MODULES, "other busybox")
    assert initramfs.initramfs_name("6.1.0-58-amd64", base) == f"initramfs-6.1.0-58-amd64-{base}.cpio.gz"


def test_default_modules_follow_vcan_vm_md() -> None:
    assert modules.DEFAULT_MODULES == (
        "virtio_ring", "virtio", "virtio_pci_legacy_dev", "virtio_pci_modern_dev", "virtio_pci", "netfs",
        "fscache", "9pnet", "9pnet_virtio", "9p", "can", "can-raw", "can-bcm", "can-gw", "can-dev", "vcan", "can-isotp",
    )


def test_init_script_content() -> None:
    text = initscript.render_init(["virtio_ring", "virtio", "can-raw", "vcan"])
    assert text.startswith("#!/bin/busybox sh\n")
    assert "for m in virtio_ring virtio can-raw vcan; do" in text
    assert 'insmod "/lib/modules/$m.ko"' in text
    for needed in (
        "/bin/busybox --install -s /bin",
        "mount -t proc proc /proc",
        "mount -t sysfs sysfs /sys",
        "mount -t devtmpfs devtmpfs /dev",
        "ip link add dev vcan0 type vcan",
        "ip link set up vcan0",
        "mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 hostroot /newroot",
        "abs_bench_job=*",
        "exec switch_root /newroot /bin/sh -c",
        "echo o >/proc/sysrq-trigger",
    ):
        assert needed in text, needed
    assert "@" + "MODULES@" not in text and "@FAIL@" not in text
    assert "tmpfs /tmp" not in text  # the host's /tmp stays visible in the guest


@pytest.mark.skipif(shutil.which("busybox") is None, reason="busybox not installed")
def test_init_script_parses_in_busybox_sh(tmp_path: Path) -> None:
    script = tmp_path / "init"
    script.write_text(initscript.render_init(list(modules.DEFAULT_MODULES)))
    subprocess.run(["busybox", "sh", "-n", str(script)], check=True)


def test_init_script_rejects_unsafe_names() -> None:
    with pytest.raises(ValueError):
        initscript.render_init(["vcan; rm -rf /"])


# --- the job script ------------------------------------------------------------------------------

def test_job_script_runs_argv_verbatim_and_reports_status(tmp_path: Path) -> None:
    status = tmp_path / "status"
    argv = ["sh", "-c", 'printf "%s|" "$@"; echo "$GREETING"; exit 5', "x", "it's", "$HOME", "a b"]
    text = job.render_script(argv, str(tmp_path), {"GREETING": "hi 'there' $x"}, str(status), "n0nce")
    script = tmp_path / "job.sh"
    script.write_text(text)
    out = subprocess.run(["sh", str(script)], capture_output=True, env={"PATH": "/usr/bin:/bin"}).stdout
    assert out == (
        job.marker("n0nce", "start") + b"\nit's|$HOME|a b|hi 'there' $x\n" + job.marker("n0nce", "end") + b"\n"
    )
    assert status.read_text().strip() == "5"


def test_job_folder_lives_off_tmp(tmp_path: Path) -> None:
    j = job.make_job(["true"], str(tmp_path), {"PATH": "/bin"})
    try:
        assert j.script.is_file() and not str(j.folder).startswith("/tmp/")
        assert j.read_status() is None
        j.status_file.write_text("3\n")
        assert j.read_status() == 3
    finally:
        j.remove()
    assert not j.folder.exists()


def test_guest_env(monkeypatch: pytest.MonkeyPatch) -> None:
    host_env = {"HOME": "/home/u", "ABS_BENCH_SCENARIO": "ice", "SECRET_TOKEN": "x", "PATH": "/odd"}
    env = job.guest_env({"EXTRA": "1", "TERM": "xterm"}, host_env)
    venv = job.project_venv()
    assert env["PATH"].startswith(f"{venv}/bin:") and "/usr/sbin" in env["PATH"]
    assert env["VIRTUAL_ENV"] == str(venv)
    assert env["ABS_BENCH_SCENARIO"] == "ice" and "SECRET_TOKEN" not in env
    assert env["PYTHONDONTWRITEBYTECODE"] == "1" and env["HOME"] == "/home/u"
    assert env["EXTRA"] == "1" and env["TERM"] == "xterm"
    with pytest.raises(BenchError, match="variable name"):
        job.guest_env({"BAD-NAME": "1"}, host_env)


# --- console filter ----------------------------------------------------------------------------------

START, END = job.marker("abc", "start"), job.marker("abc", "end")


def _filtered(chunks: list[bytes]) -> tuple[bytes, ConsoleFilter]:
    out: list[bytes] = []
    console = ConsoleFilter(START, END, out.append)
    for chunk in chunks:
        console.feed(chunk)
    console.finish()
    return b"".join(out), console


def test_console_passes_only_the_command_output() -> None:
    raw = (b"\x1bc\x1b[2JSeaBIOS\r\nBooting from ROM...\r\n" + START + b"\r\nhello\r\n"
           b"no newline" + END + b"\r\n[    3.5] reboot: Power down\r\n")
    whole, console = _filtered([raw])
    assert whole == b"hello\nno newline"
    assert console.started and console.ended and console.failure is None
    bytewise, _ = _filtered([raw[i:i + 1] for i in range(len(raw))])  # markers split across reads
    assert bytewise == whole


def test_console_streams_before_the_end() -> None:
    out: list[bytes] = []
    console = ConsoleFilter(START, END, out.append)
    console.feed(START + b"\r\nline 1\r\nprogress 50%")
    assert b"".join(out) == b"line 1\nprogress 50%"  # nothing held back waiting for more


def test_console_reports_a_failed_boot() -> None:
    _, console = _filtered([b"SeaBIOS\r\n", f"{initscript.FAIL_MARKER} insmod 9p failed\r\n".encode()])
    assert not console.started
    assert console.failure == "insmod 9p failed"
    assert "SeaBIOS" in console.tail


def test_console_flushes_when_guest_dies_mid_command() -> None:
    whole, console = _filtered([START + b"\r\npartial", b" line\r"])
    assert whole == b"partial line\r" and not console.ended


# --- QEMU command and process control (no boot) -----------------------------------------------------

def test_qemu_command_follows_the_recipe() -> None:
    argv = guest.qemu_command(Path("/k/vmlinux"), Path("/c/initrd.gz"), Path("/var/tmp/j/job.sh"))
    line = " ".join(argv)
    assert argv[0] == "qemu-system-x86_64"
    for part in ("-accel tcg,thread=multi", "-nic none", "-nographic", "-no-reboot", "-smp 2", "-m 2048",
                 "-kernel /k/vmlinux", "-initrd /c/initrd.gz",
                 "local,path=/,mount_tag=hostroot,security_model=passthrough,multidevs=remap,id=hostroot"):
        assert part in line, part
    append = argv[argv.index("-append") + 1]
    assert append.split() == ["console=ttyS0", "panic=-1", "quiet", "loglevel=1", "abs_bench_job=/var/tmp/j/job.sh"]
    assert "-netdev" not in argv and "-device" not in argv


def test_run_qemu_streams_and_returns_status() -> None:
    out: list[bytes] = []
    console = ConsoleFilter(START, END, out.append)
    fake = ["sh", "-c", r'printf "boot\r\n%s\r\nhi\r\n%s\r\n" "$0" "$1"; exit 3', START.decode(), END.decode()]
    outcome = guest.run_qemu(fake, console, timeout_s=10)
    assert outcome == guest.Outcome(3, False)
    assert b"".join(out) == b"hi\n"


def test_run_qemu_kills_on_timeout() -> None:
    console = ConsoleFilter(START, END, lambda data: None)
    began = time.monotonic()
    outcome = guest.run_qemu(["sleep", "30"], console, timeout_s=0.3)
    assert outcome.timed_out and time.monotonic() - began < 5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"argv": []}, "no command"),
        ({"argv": "candump vcan0"}, "list of arguments"),
        ({"argv": ["echo", 3]}, "must be a string"),
        ({"argv": ["true"], "timeout_s": 0}, "timeout must be positive"),
        ({"argv": ["true"], "cwd": "/no/such/folder"}, "no such folder"),
    ],
)
def test_run_in_guest_rejects_bad_arguments(monkeypatch: pytest.MonkeyPatch, kwargs: dict, message: str) -> None:
    monkeypatch.setattr(guest.kernels, "fetch", lambda cache: pytest.fail("must not fetch"))
    argv = kwargs.pop("argv")
    with pytest.raises(BenchError, match=message):
        vcan_vm.run_in_guest(argv, **kwargs)


def test_run_in_guest_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(guest, "available", lambda: (False, f"missing cpio; install with: {prereqs.INSTALL_LINE}"))
    with pytest.raises(BenchError, match="apt-get install qemu-system-x86 busybox-static cpio kmod can-utils"):
        vcan_vm.run_in_guest(["true"])


def test_available_names_missing_tools(monkeypatch: pytest.MonkeyPatch) -> None:
    real = prereqs.which
    monkeypatch.setattr(prereqs, "which", lambda name: None if name in ("cpio", "qemu-system-x86_64") else real(name))
    ok, why = prereqs.available()
    assert not ok
    assert "cpio" in why and "qemu-system-x86" in why
    assert why.endswith("apt-get install qemu-system-x86 busybox-static cpio kmod can-utils")


def test_is_static_elf(tmp_path: Path) -> None:
    assert not prereqs.is_static_elf(Path(sys.executable).resolve())  # a dynamic python
    (tmp_path / "text").write_text("#!/bin/sh\n")
    assert not prereqs.is_static_elf(tmp_path / "text")
    busybox = initramfs.find_busybox()
    if busybox is not None and "static" in subprocess.run(["file", "-L", str(busybox)], capture_output=True,
                                                          text=True).stdout:
        assert prereqs.is_static_elf(busybox)


def test_extract_vmlinux_from_bzimage() -> None:
    elf = b"\x7fELF" + bytes(range(256)) * 8
    for packed in (lzma.compress(elf, format=lzma.FORMAT_XZ), gzip.compress(elf)):
        assert bootimage.extract_vmlinux(b"MZ setup \xfd7zXZ\x00 noise" + packed + b"trailer") == elf
    assert bootimage.extract_vmlinux(b"MZ nothing here") is None


# --- vcan0 on the host --------------------------------------------------------------------------------

def test_vcan0_status_reads_sysfs(tmp_path: Path) -> None:
    (tmp_path / "vcan0").mkdir()
    (tmp_path / "vcan0" / "flags").write_text("0x40c1\n")
    assert host.vcan0_status(tmp_path) == (True, "vcan0 exists and is up")
    (tmp_path / "vcan0" / "flags").write_text("0x80\n")
    up, why = host.vcan0_status(tmp_path)
    assert not up and "down" in why


def test_bring_up_without_root(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(host, "_NET", tmp_path)
    monkeypatch.setattr(host.os, "geteuid", lambda: 1000)
    monkeypatch.setattr(host, "_modprobe", lambda args: (True, "the kernel has the vcan module"))
    assert host.bring_up_vcan0() == (False, "creating vcan0 needs root")
    monkeypatch.setattr(host, "_modprobe", lambda args: (False, "the running kernel X has no vcan module"))
    assert host.bring_up_vcan0() == (False, "the running kernel X has no vcan module")


# --- the abs-bench vcan subcommand ----------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="abs-bench")
    vcan_cmd.add_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def test_vm_arguments(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = {}
    monkeypatch.setattr(vcan_vm, "run_in_guest", lambda argv, **kw: seen.update(argv=argv, **kw) or 7)
    args = _parser().parse_args(["vcan", "vm", "--timeout", "30", "--env", "A=x=y", "--", "python", "-c", "1", "--x"])
    assert args.func(args) == 7
    assert seen == {"argv": ["python", "-c", "1", "--x"], "timeout_s": 30.0, "cwd": None, "env": {"A": "x=y"}}


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["vcan", "vm"], "no command"),
        (["vcan", "vm", "--"], "no command"),
        (["vcan", "vm", "--timeout", "0", "--", "true"], "positive"),
        (["vcan", "vm", "--env", "NOEQUALS", "--", "true"], "NAME=VALUE"),
    ],
)
def test_vm_bad_arguments(argv: list[str], message: str) -> None:
    args = _parser().parse_args(argv)
    with pytest.raises(BenchError, match=message):
        args.func(args)


def test_up_prints_the_commands_and_fails_in_one_line(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setattr(vcan_vm, "bring_up_vcan0", lambda: (False, "the running kernel X has no vcan module"))
    args = _parser().parse_args(["vcan", "up"])
    with pytest.raises(BenchError) as caught:
        args.func(args)
    assert "\n" not in str(caught.value) and "no vcan module" in str(caught.value)
    lines = [ln.strip() for ln in capsys.readouterr().out.splitlines()]
    for command in ("sudo modprobe vcan", "sudo ip link add dev vcan0 type vcan", "sudo ip link set up vcan0"):
        assert command in lines


def test_status_exit_code(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setattr(vcan_vm, "vcan0_status", lambda: (False, "vcan0 does not exist; no vcan module"))
    monkeypatch.setattr(vcan_vm, "available", lambda: (False, "missing cpio"))
    args = _parser().parse_args(["vcan", "status"])
    assert args.func(args) == 1
    assert "vcan0 does not exist" in capsys.readouterr().out


# --- one real boot -------------------------------------------------------------------------------------

GUEST_CHECK = r"""
ip link show vcan0 || exit 10
candump -n 1 vcan0 & sleep 1; cansend vcan0 123#DEADBEEF; wait || exit 11
"$PYTHON" -c '
import can
with can.Bus(interface="socketcan", channel="vcan0") as tx, can.Bus(interface="socketcan", channel="vcan0") as rx:
    tx.send(can.Message(arbitration_id=0x1A0, data=b"\x01\x02\x03", is_extended_id=False))
    msg = rx.recv(timeout=10)
    print("python-can:", hex(msg.arbitration_id), msg.data.hex())
' || exit 12
"""


@pytest.mark.slow
def test_guest_has_working_vcan0(capfd: pytest.CaptureFixture[str]) -> None:
    ok, why = vcan_vm.available()
    if not ok:
        if os.environ.get("ABS_BENCH_REQUIRE_VCAN") == "1":  # CI: a missing guest is a failure
            pytest.fail(f"QEMU guest not available: {why}")
        pytest.skip(f"QEMU guest not available: {why}")
    python = str(job.project_venv() / "bin" / "python")
    status = vcan_vm.run_in_guest(["sh", "-c", GUEST_CHECK], timeout_s=300, env={"PYTHON": python})
    out = capfd.readouterr().out
    assert status == 0, out
    assert "vcan0:" in out and "link/can" in out
    assert "123   [4]  DE AD BE EF" in out
    assert "python-can: 0x1a0 010203" in out
