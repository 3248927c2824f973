"""The paper's stated numbers for Figs. 5-8 against ours: the figures of merit the paper
quotes, measured on a trace, and overlays of our curves on the paper's points.

The paper's points are in ``docs/paper_points.csv`` (read from the paper's text and axis
labels, each with its source). ``abs-bench report`` runs each figure under the
calibration (``paper-figN-calibrated``) and under the physical defaults (``paper-figN``)
and prints, per figure, the paper's number beside both (docs/MODEL.md, section 8).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

POINTS_CSV = Path(__file__).resolve().parents[2] / "docs" / "paper_points.csv"

TRACK_FROM_S = 0.5  # Fig. 8's claim is judged from here on (the estimate has converged)
MIN_SPEED_MPS = 1.0  # below it the ECU hands over to the driver (docs/MODEL.md, section 2.8)
SETTLE = 0.005  # a target counts as reached once |slip - target| <= this


@dataclass(frozen=True)
class PaperPoint:
    """One row of docs/paper_points.csv."""

    figure: int
    panel: str
    quantity: str
    t_s: float | None
    t_end_s: float | None
    kind: str
    value: float
    unit: str
    how: str
    source: str


def paper_points(path: Path = POINTS_CSV) -> list[PaperPoint]:
    """The paper's points (comment lines start with #)."""
    with path.open() as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))

    def num(x: str) -> float | None:
        return float(x) if x.strip() else None

    return [
        PaperPoint(int(r["figure"]), r["panel"], r["quantity"], num(r["t_s"]), num(r["t_end_s"]), r["kind"],
                   float(r["value"]), r["unit"], r["how"], r["source"])  # fmt: skip
        for r in rows
    ]


def _first(mask: np.ndarray) -> int | None:
    hit = np.flatnonzero(mask)
    return int(hit[0]) if hit.size else None


def reach_times(cols: dict[str, np.ndarray], phi: float) -> list[tuple[float, float | None, float | None]]:
    """Per constant target: (its start [s], time to the boundary layer |s| <= phi [s], time
    to |slip - target| <= SETTLE [s]), each counted from the target's start."""
    t, target = cols["t_s"], cols["slip_target"]
    edges = [0, *(np.flatnonzero(np.diff(target) != 0) + 1).tolist(), len(t)]
    out = []
    for a, b in zip(edges, edges[1:]):
        if b <= a:
            continue
        r = _first(np.abs(cols["s"][a:b]) <= phi)
        s = _first(np.abs(cols["slip"][a:b] - target[a:b]) <= SETTLE)
        out.append((float(t[a]), None if r is None else float(t[a + r] - t[a]), None if s is None else float(t[a + s] - t[a])))
    return out


def figure_numbers(figure: int, cols: dict[str, np.ndarray], *, phi: float, T_max: float, g: float,
                   stopped: bool) -> dict[str, float | None]:  # fmt: skip
    """The numbers the paper states for ``figure``, measured on one trace (keys as in
    ``ROWS``; None where a run does not get there)."""
    t, v = cols["t_s"], cols["v_mps"]
    period = float(t[1] - t[0]) if len(t) > 1 else 1e-3
    slip, target = cols["slip"], cols["slip_target"]
    err = np.abs(slip - target)
    reaches = reach_times(cols, phi)
    out: dict[str, float | None] = {"stopped": 1.0 if stopped else 0.0}
    i1 = int(round(1.0 / period))
    out["decel_first_second_g"] = (float(v[0]) - float(v[i1])) / g if len(v) > i1 else None
    if figure == 5:
        r = reaches[0][1]
        out["reach_layer_s"] = r
        if r is not None:  # how long the torque sat at its limit while reaching
            n = max(1, int(round(r / period)))
            out["at_limit_while_reaching"] = float(np.mean(cols["brake_torque_nm"][:n] >= T_max - 1e-6))
    if figure == 6:
        out["settle_s"] = reaches[0][2]
        step = [r for r in reaches if r[0] > 2.0]
        out["step_settle_s"] = step[0][2] if step else None
        out["step_reach_layer_s"] = step[0][1] if step else None
        free = cols["brake_torque_cmd_nm"] < T_max - 1e-9

        def dev(a: float, b: float) -> float | None:
            m = (t >= a) & (t < b) & free
            return float(err[m].max()) if m.any() else None

        out["slip_dev_b2N"] = dev(0.4, 1.0)
        out["slip_dev_icy"] = dev(1.5, 2.1)
    if figure in (7, 8) and "v_est_mps" in cols:
        m = (t >= TRACK_FROM_S) & (v > MIN_SPEED_MPS)
        rel = (cols["v_est_mps"] - v) / v
        out["v_err_max"] = float(np.abs(rel[m]).max()) if m.any() else None
        settled = np.zeros(len(t), dtype=bool)
        edges = [0, *(np.flatnonzero(np.diff(target) != 0) + 1).tolist(), len(t)]
        for a, b in zip(edges, edges[1:]):
            s = _first(err[a:b] <= SETTLE)
            if s is not None:
                settled[a + s : b] = True
        m2 = settled & (v > MIN_SPEED_MPS)
        out["slip_err_max"] = float(err[m2].max()) if m2.any() else None
        last = (t >= t[-1] - 1.0) & (v > MIN_SPEED_MPS)
        out["slip_true_last_s"] = float(np.mean(slip[last])) if last.any() else None
        out["slip_est_last_s"] = float(np.mean(cols["slip_est"][last])) if last.any() else None
    return out


# (figure, key, what, the paper's number as text, format): the report's rows, per figure.
ROWS: tuple[tuple[int, str, str, str, str], ...] = (
    (5, "decel_first_second_g", "mean deceleration over the first second [g]", "about 0.56", ".3f"),
    (5, "reach_layer_s", "time to the boundary layer [s]", "> 0.1", ".3f"),
    (5, "at_limit_while_reaching", "share of the reaching with the torque at T_max", "limited (1000 N m)", ".2f"),
    (6, "settle_s", "-0.12 reached (+-0.005) [s]", "about 0.1", ".3f"),
    (6, "slip_dev_b2N", "max |slip - target|, b2N +-10 % (0.4-1 s)", "no significant deviation", ".4f"),
    (6, "slip_dev_icy", "max |slip - target|, icy patch (1.5-2.1 s)", "unaffected", ".4f"),
    (6, "step_settle_s", "new target reached after the 2.1 s step [s]", "< 0.1", ".3f"),
    (7, "v_err_max", "max |v_est - v| / v from 0.5 s", "steady error", ".4f"),
    (7, "slip_true_last_s", "true slip, last second (target -0.12)", "off target", ".3f"),
    (7, "slip_est_last_s", "estimated slip, last second", "-0.12", ".3f"),
    (8, "stopped", "the stop completes (1 yes, 0 no)", "yes", ".0f"),
    (8, "v_err_max", "max |v_est - v| / v from 0.5 s", "tracked (our claim: < 0.02)", ".4f"),
    (8, "slip_err_max", "max |slip - target| once settled", "comparable to full state", ".4f"),
)


def overlay_figure(figure: int, runs: dict[str, dict[str, np.ndarray]], points: list[PaperPoint], out: Path) -> Path:
    """Our slip, speed drop and torque curves (one line per run label) with the paper's
    points of ``figure`` as markers; a PNG at ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    for i, (label, c) in enumerate(runs.items()):
        t, col = c["t_s"], f"C{i}"  # one colour per run in every panel
        ax[0].plot(t, c["slip"], color=col, label=f"slip, {label}")
        if figure in (7, 8) and "slip_est" in c:
            ax[0].plot(t, c["slip_est"], ":", color=col, label=f"slip estimate, {label}")
        ax[1].plot(t, c["v_mps"] - c["v_mps"][0], color=col, label=label)
        ax[2].plot(t, -c["brake_torque_nm"], color=col, label=label)
    mine = [p for p in points if p.figure == figure]
    panel_ax = {"b": ax[0], "a": ax[1], "c": ax[2], "d": ax[0]}
    for p in mine:
        a = panel_ax[p.panel]
        if p.t_s is None:
            continue
        if p.quantity in ("slip", "slip_target", "slip_est", "speed_drop_mps", "torque_nm"):
            if p.t_end_s is None:
                a.plot([p.t_s], [p.value], "kD", ms=6, mfc="none")
            else:  # a value stated over a span
                a.plot([p.t_s, p.t_end_s], [p.value] * 2, "k--", lw=1.2)
        elif p.quantity.endswith("_s"):  # a time: a vertical marker at the stated time
            a.axvline(p.t_s + p.value, color="k", lw=0.8, ls="--")
    ax[0].set_title(f"Fig. {figure} (b) slip; diamonds, dashes: the paper's text")
    ax[0].set_ylim(-0.3, 0.02)
    ax[1].set_title("(a) vehicle speed drop v - v0 [m/s]")
    ax[2].set_title("(c) torque T = -T_b [N m]")
    for a in ax:
        a.set_xlim(0, 2.5 if figure in (5, 6) else 3.0)
        a.grid(True, lw=0.3)
        a.set_xlabel("t [s]")
        a.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
