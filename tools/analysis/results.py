"""Writing a run's results: trace.csv, params.json, summary.json and the figure."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from ecu.config import EcuConfig
from plant_emulator.plant import PlantConfig
from plant_emulator.tyre import BurckhardtCurve, PaperCurve

from tools.analysis.figures import paper_figure
from tools.analysis.summary import clean, summarise
from tools.analysis.trace import write_csv


def plant_params(p: PlantConfig) -> dict[str, Any]:
    """The plant's physical parameters in SI units (the keys of params.json)."""
    v = p.vehicle
    curve = p.curve
    out: dict[str, Any] = {
        "J_w": v.J_w, "r_w": v.r_w, "M_v": v.M_v, "N_v": v.N_v, "N_w": v.N_w, "C_v": v.C_v, "g": v.g,
        "mu_p": p.road.mu_peak,
        "lambda_p": curve.lambda_p if isinstance(curve, PaperCurve) else curve.peak_slip,
        "T_max": p.actuator.T_max, "period_s": p.period_s,
        "b1N": v.b1N, "b2N": v.b2N, "b3": v.b3,
        "tyre": {"model": "paper"} if isinstance(curve, PaperCurve) else {"model": "burckhardt", **asdict(curve)},
        "road": {"by": p.road.by, "segments": [asdict(s) for s in p.road.segments]},
        "actuator": {"tau_s": p.actuator.tau_s, "rate_nm_per_s": p.actuator.rate_nm_per_s},
        "sensor": asdict(p.sensor),
        "driver": asdict(p.driver),
        "v0_mps": p.v0_mps, "slip0": p.slip0,
        "b2N_changes": [asdict(c) for c in p.b2n_changes],
    }  # fmt: skip
    if v.F_w_per_radps:
        out["F_w_per_radps"] = v.F_w_per_radps
    return out


def write_results(out: Path, scenario: str, cols: dict[str, np.ndarray], pcfg: PlantConfig, ecfg: EcuConfig,
                  stopped: bool, extra: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """Write the four results into ``out`` and return the summary."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "trace.csv", cols)
    ctrl = ecfg.core.controller.p
    params = plant_params(pcfg)
    params["controller"] = {k: (asdict(v) if hasattr(v, "__dataclass_fields__") else v) for k, v in
                            ((f, getattr(ctrl, f)) for f in ctrl.__dataclass_fields__)}  # fmt: skip
    params["feedback"] = ecfg.feedback
    params["scenario"] = scenario
    (out / "params.json").write_text(json.dumps(clean(params), indent=2, default=_json_default) + "\n")
    summary = summarise(cols, period_s=pcfg.period_s, phi=ctrl.phi, road=pcfg.road, g=pcfg.vehicle.g,
                        T_max=min(ctrl.T_max, pcfg.actuator.T_max), stopped=stopped,
                        drag_per_mass=pcfg.vehicle.C_v / pcfg.vehicle.M_v)  # fmt: skip
    summary = {"scenario": scenario, "feedback": ecfg.feedback, **summary, **(extra or {})}
    summary["figure"] = str(paper_figure(cols, out / "figure.png", title=f"{scenario} ({ecfg.feedback} feedback)", phi=ctrl.phi,
                                         feedback=ecfg.feedback))
    (out / "summary.json").write_text(json.dumps(clean(summary), indent=2) + "\n")
    return summary


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and math.isinf(o):
        return None
    return str(o)
