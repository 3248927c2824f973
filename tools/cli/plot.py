"""``abs-bench plot``: chosen signals of a capture over time, as a PNG.

    abs-bench plot out/run/capture.log                        # the default signals
    abs-bench plot out/run/capture.log --signals WheelSpeed.WheelSpeedMeas,SlipTrue --out w.png

One panel per unit (rad/s, m/s, Nm, slip), the time axis in seconds from the capture's
first frame. Values are drawn as steps: a CAN signal holds its value until the next
frame. Only accepted frames are plotted (a frame with a bad CRC carries no value).
``cantools plot`` draws candump ``.log`` captures too; see ``tools/CAPTURES.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dbc import Codec

from tools.analysis.capture_log import Capture, load_codec, read_capture
from tools.errors import BenchError

DEFAULT_SIGNALS = ("WheelSpeedMeas", "BrakeTorqueReq", "VehicleSpeedEst", "SlipEst", "SlipTarget",
                   "VehicleSpeedTrue", "SlipTrue")  # fmt: skip


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="plot a capture's signals over time (PNG)",
                       description="Plot signals of a capture (.log, .asc, .blf) over time, one panel per unit.")  # fmt: skip
    p.add_argument("log", type=Path, metavar="LOG", help="capture file (.log, .asc or .blf)")
    p.add_argument("--out", type=Path, help="PNG to write (default: LOG's name with _signals.png)")
    p.add_argument("--signals", default=",".join(DEFAULT_SIGNALS),
                   help="comma-separated Msg.Sig or Sig (DBC names); default: %(default)s")  # fmt: skip
    p.add_argument("--dbc", type=Path, help="DBC to decode with (default: the packaged abs_bench.dbc)")
    p.set_defaults(func=run)


def resolve_signals(codec: Codec, text: str) -> list[tuple[str, str, str]]:
    """``Msg.Sig`` or ``Sig`` items -> (message, signal, unit); BenchError for an unknown one."""
    known = {(s.name, f.signal.name): f.signal.unit or "" for s in codec.specs for f in s.fields}
    out = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        msg, _, sig = item.rpartition(".")
        hits = [(m, s, u) for (m, s), u in known.items() if s == sig and (not msg or m == msg)]
        if len(hits) != 1:
            why = "is ambiguous" if hits else "is not a decoded signal of the DBC"
            raise BenchError(f"--signals: {item!r} {why} (use Msg.Sig, e.g. WheelSpeed.WheelSpeedMeas)")
        out.append(hits[0])
    if not out:
        raise BenchError("--signals: no signal given")
    return out


def plot_signals(cap: Capture, signals: list[tuple[str, str, str]], out: Path) -> tuple[Path, list[str]]:
    """Write the PNG; returns it and the signals left out for want of frames."""
    import matplotlib

    matplotlib.use("Agg")  # files only: these machines have no screen
    import matplotlib.pyplot as plt

    t0 = cap.t_s[0]
    units = list(dict.fromkeys(u for _, _, u in signals))  # panels in first-mention order
    fig, axes = plt.subplots(len(units), 1, figsize=(10, 2.6 * len(units) + 0.6), sharex=True, squeeze=False)
    missing = []
    tracks = {}
    for msg, sig, unit in signals:
        if msg not in tracks:
            tracks[msg] = cap.track(msg)
        track = tracks[msg]
        if len(track) == 0:
            missing.append(f"{msg}.{sig}")
            continue
        ax = axes[units.index(unit), 0]
        ax.plot(track.t_s - t0, track.signal(sig), drawstyle="steps-post", linewidth=0.9, label=f"{msg}.{sig}")
    for ax, unit in zip(axes[:, 0], units):
        ax.set_ylabel(unit or "-")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(loc="best", fontsize="small")
    axes[-1, 0].set_xlabel("time since the first frame [s]")
    fig.suptitle(cap.path.name if cap.path else "capture")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out, missing


def run(args: argparse.Namespace) -> int:
    codec = load_codec(args.dbc)
    signals = resolve_signals(codec, args.signals)  # before reading: a typo fails fast
    cap = read_capture(args.log, codec)
    out = args.out or args.log.with_name(args.log.stem + "_signals.png")
    if all(len(cap.indices(m)) == 0 for m, _, _ in signals):
        raise BenchError(f"{args.log}: no frames of {', '.join(sorted({m for m, _, _ in signals}))}")
    path, missing = plot_signals(cap, signals, out)
    if missing:
        print(f"abs-bench plot: no accepted frames for {', '.join(missing)}: left out", file=sys.stderr)
    print(f"wrote {path}")
    return 0
