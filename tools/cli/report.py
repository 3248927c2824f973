"""``abs-bench report``: run the paper's and the surfaces' scenarios offline and print
the README's results tables (markdown), from numbers measured in this run."""

from __future__ import annotations

import argparse
from pathlib import Path

from scenarios.reader import load


PAPER = ("paper-fig5", "paper-fig6")
SURFACES = ("dry", "wet", "snow", "ice")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="print the README's results tables, measured now")
    p.add_argument("--out", type=Path, default=Path("out/report"), help="where each run's results go")
    p.set_defaults(func=run)


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def run(args: argparse.Namespace) -> int:
    from tools.sim.offline import bus_quantiser, simulate  # heavy imports (matplotlib) only when run
    from tools.analysis.results import write_results

    q = bus_quantiser()
    summaries = {}
    for name in (*PAPER, *SURFACES):
        r = simulate(load(name), quantiser=q)
        summaries[name] = write_results(args.out / name, name, r.columns, r.plant_cfg, r.ecu_cfg, r.stopped)
    print("| scenario | reached (layer) s | settled (+-0.005) s | slip error RMS / max | decel. 1st s [g] | time at T_max s | stop distance m |")
    print("|---|---|---|---|---|---|---|")
    for name in PAPER:
        s = summaries[name]
        reach = ", ".join(f"{_fmt(r['reached_s'], '.3f')}" for r in s["reaching"])
        settle = ", ".join(f"{_fmt(r['settled_s'], '.3f')}" for r in s["reaching"])
        print(f"| {name} | {reach} | {settle} | {_fmt(s['slip_error_rms'], '.4f')} / {_fmt(s['slip_error_max'], '.4f')} | "
              f"{_fmt(s['mean_decel_first_second_g'], '.3f')} | {s['time_at_torque_limit_s']:.3f} | {_fmt(s['stop_distance_m'], '.2f')} |")  # fmt: skip
    print()
    print("| surface | peak mu | stop time s | stop distance m | limit v0^2/(2 mu g) m | ratio | limit with drag m | ratio with drag |")
    print("|---|---|---|---|---|---|---|---|")
    for name in SURFACES:
        s = summaries[name]
        print(f"| {name} | {s['mu_p_road']:.3f} | {_fmt(s['stop_time_s'], '.2f')} | {_fmt(s['stop_distance_m'], '.1f')} | "
              f"{s['physical_limit_stop_distance_m']:.1f} | {_fmt(s['stop_distance_ratio'], '.3f')} | "
              f"{s['physical_limit_with_drag_m']:.1f} | {_fmt(s['stop_distance_ratio_with_drag'], '.3f')} |")  # fmt: skip
    print()
    _paper_figures(args.out, q)
    print()
    _robustness(args.out, q)
    print(f"\nresults of each run in {args.out}/<scenario>/")
    return 0


def _robustness(out: Path, q) -> None:
    """Each observer on each surface with the model's peak fixed at 0.7, without and with
    sensor noise (0.1 rad/s): RMS vehicle-speed error while ABS is active, stop distance.
    The controller is the paper's (fixed target -0.12), as in the paper's Figs. 7 and 8: the
    table compares the observers, not the controllers."""
    import numpy as np

    from tools.sim.offline import simulate

    print("| observer | sensor noise | " + " | ".join(f"{s}: v error RMS m/s, stop m" for s in SURFACES) + " |")
    print("|---|---|" + "---|" * len(SURFACES))
    for feedback in ("ekf", "sliding"):
        for noise in (0.0, 0.1):
            cells = []
            for name in SURFACES:
                doc = load(name).with_values("observer", feedback=feedback, mu_p_model=0.7)
                doc = doc.with_values("sensor", noise_std=f"{noise} rad/s").with_values("controller", kind="paper")
                r = simulate(doc, quantiser=q)
                c = r.columns
                m = (c["mode"] == 1) & (c["v_mps"] > 1.0)
                rms = float(np.sqrt(np.mean((c["v_est_mps"][m] - c["v_mps"][m]) ** 2))) if m.any() else float("nan")
                stop = f"{c['distance_m'][-1]:.1f}" if r.stopped else "no stop"
                cells.append(f"{rms:.3f}, {stop}")
            print(f"| {feedback} | {noise:g} rad/s | " + " | ".join(cells) + " |")


# Each figure under the calibration and under the physical defaults; Fig. 8's defaults also
# with the paper's constant-gain observer (adapt = false), the issue's point of comparison.
CALIBRATED = {5: "paper-fig5-calibrated", 6: "paper-fig6-calibrated", 7: "paper-fig7-calibrated", 8: "paper-fig8-calibrated"}
DEFAULTS = {5: "paper-fig5", 6: "paper-fig6", 7: "paper-fig7", 8: "paper-fig8"}


def _paper_figures(out: Path, q) -> None:
    """The paper's stated numbers beside ours (calibrated, physical defaults), and the
    overlays of our curves on the paper's points (out/overlay-figN.png)."""
    from tools.analysis.paper_figures import ROWS, figure_numbers, overlay_figure, paper_points
    from tools.sim.offline import simulate

    points = paper_points()
    measured: dict[tuple[int, str], dict] = {}
    for fig in (5, 6, 7, 8):
        runs = {"calibrated": load(CALIBRATED[fig]), "physical defaults": load(DEFAULTS[fig])}
        if fig == 8:
            runs["physical defaults, adapt = false"] = load(DEFAULTS[fig]).with_values("observer", adapt=False)
        traces = {}
        for label, doc in runs.items():
            r = simulate(doc, quantiser=q)
            ctrl = r.ecu_cfg.core.controller.p
            T_max = min(ctrl.T_max, r.plant_cfg.actuator.T_max)
            measured[(fig, label)] = figure_numbers(fig, r.columns, phi=ctrl.phi, T_max=T_max,
                                                    g=r.plant_cfg.vehicle.g, stopped=r.stopped)  # fmt: skip
            traces[label] = r.columns
        overlay_figure(fig, traces, points, out / f"overlay-fig{fig}.png")
    print("| figure | quantity | the paper | calibrated | physical defaults |")
    print("|---|---|---|---|---|")
    for fig, key, what, paper, spec in ROWS:
        cal = _fmt(measured[(fig, "calibrated")].get(key), spec)
        phys = _fmt(measured[(fig, "physical defaults")].get(key), spec)
        if fig == 8:
            phys += f" (adapt = false: {_fmt(measured[(fig, 'physical defaults, adapt = false')].get(key), spec)})"
        print(f"| Fig. {fig} | {what} | {paper} | {cal} | {phys} |")
    print(f"\noverlays of ours on the paper's points: {out}/overlay-fig5.png ... overlay-fig8.png")
