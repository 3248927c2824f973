"""``abs-bench vcan``: vcan0 on this host (``up``, ``status``), or in a QEMU guest (``vm``)."""

from __future__ import annotations

import argparse

from tools import vcan_vm
from tools.errors import BenchError


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``vcan up``, ``vcan status`` and ``vcan vm`` under ``abs-bench``."""
    parser = subparsers.add_parser(
        "vcan", help="create vcan0, show its state, or run a command in a QEMU guest that has it",
        description=__doc__.splitlines()[0].replace("``", "`"),
    )
    sub = parser.add_subparsers(dest="vcan_command", required=True, metavar="ACTION")

    up = sub.add_parser("up", help="create vcan0 and set it up (as root), else print the commands")
    up.set_defaults(func=cmd_up)

    status = sub.add_parser("status", help="show vcan0 on this host and whether the QEMU guest can run"
                            " (exit 0 when vcan0 is up here)")
    status.set_defaults(func=cmd_status)

    vm = sub.add_parser(
        "vm", help="run CMD as root in a QEMU guest with real SocketCAN and vcan0 up",
        usage="abs-bench vcan vm [--timeout S] [--cwd DIR] [--env NAME=VALUE] -- CMD [ARG ...]",
        description="Boot Debian's kernel under QEMU (TCG, no network) with the host's / shared, "
        "run CMD there and return its exit status (124 on timeout). The first run downloads "
        "the kernel and builds the initramfs into $ABS_BENCH_VM_CACHE (~/.cache/abs-bench/vcan-vm).",
    )
    vm.add_argument("--timeout", type=float, default=600.0, metavar="S",
                    help="kill the guest after S seconds (default 600)")
    vm.add_argument("--cwd", metavar="DIR", help="folder to run CMD in (default: the current one)")
    vm.add_argument("--env", action="append", default=[], metavar="NAME=VALUE",
                    help="extra environment for CMD (repeatable)")
    vm.add_argument("cmd", nargs=argparse.REMAINDER, metavar="CMD", help="the command, after --")
    vm.set_defaults(func=cmd_vm)


def cmd_up(args: argparse.Namespace) -> int:
    """Create vcan0 here; when that cannot be done, print the commands to run and say why."""
    done, why = vcan_vm.bring_up_vcan0()
    if done:
        print(why)
        return 0
    print("vcan0 could not be created here. With a kernel that has CAN, run:")
    for line in vcan_vm.SETUP_COMMANDS:
        print(f"  {line}")
    hint = "; for real SocketCAN in a QEMU guest: abs-bench vcan vm -- CMD" if vcan_vm.available()[0] else ""
    raise BenchError(f"{why}{hint}")


def cmd_status(args: argparse.Namespace) -> int:
    """Print vcan0's state on this host and the guest's readiness; 0 if vcan0 is up here."""
    up, why = vcan_vm.vcan0_status()
    print(f"host:  {why}")
    ok, what = vcan_vm.available()
    print(f"guest: {'ready' if ok else 'not available'}: {what}")
    if ok:
        cached = sorted(p.name for p in vcan_vm.cache_dir().glob("initramfs-*.cpio.gz"))
        state = f"cached {', '.join(cached)}" if cached else "nothing cached yet (first run downloads the kernel)"
        print(f"cache: {vcan_vm.cache_dir()}: {state}")
    return 0 if up else 1


def parse_env(pairs: list[str]) -> dict[str, str]:
    """``["A=1", "B=x=y"]`` -> ``{"A": "1", "B": "x=y"}``; a pair without ``=`` is a BenchError."""
    env = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise BenchError(f"--env wants NAME=VALUE, not {pair!r}")
        env[name] = value
    return env


def cmd_vm(args: argparse.Namespace) -> int:
    """Run the command after ``--`` in the guest and return its exit status."""
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        raise BenchError("no command: abs-bench vcan vm [--timeout S] -- CMD [ARG ...]")
    if not args.timeout > 0:
        raise BenchError(f"--timeout must be positive, not {args.timeout:g}")
    return vcan_vm.run_in_guest(cmd, timeout_s=args.timeout, cwd=args.cwd, env=parse_env(args.env))
