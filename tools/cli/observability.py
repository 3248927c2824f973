"""``abs-bench observability``: the rank of dO/dx (App. B) along a scenario's run.

The run is simulated offline; at every period the Jacobian of O = [y, dy/dt, d2y/dt2]
is formed analytically (eq. 30, B2-B4) and by central differences on the ECU's nominal
model at the true states and the applied torque, the two are compared, and the points
where the rank drops below 2 are reported. App. B expects a drop only at the peak of the
mu curve with the input of (B7); the command checks that point too.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from scenarios.reader import builtin_names, load


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("observability", help="rank of the observability Jacobian along a run (App. B)")
    p.add_argument("--scenario", required=True, help=f"a built-in name ({', '.join(builtin_names())}) or a path")
    p.add_argument("--rtol", type=float, default=1e-6, help="singular values below rtol * largest count as zero")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ecu import observability as ob
    from ecu.observers_config import nominal_model
    from scenarios.common import read_vehicle

    from tools.sim.offline import bus_quantiser, simulate

    doc = load(args.scenario)
    result = simulate(doc, quantiser=bus_quantiser())
    c = result.columns
    ctrl = result.ecu_cfg.core.controller.p
    model = nominal_model(read_vehicle(doc), ctrl.mu_p_nominal, ctrl.lambda_p)
    active = (c["mode"] == 1) & (c["omega_v_radps"] > 1.0)
    x1, x2, u = c["omega_v_radps"][active], c["omega_w_radps"][active], -c["brake_torque_nm"][active]
    t = c["t_s"][active]
    ratio = np.empty(x1.size)
    diff = np.empty(x1.size)
    ranks = np.empty(x1.size, dtype=int)
    for i in range(x1.size):
        ja = ob.observability_jacobian(model, x1[i], x2[i], u[i])
        jn = ob.observability_jacobian_numeric(model, x1[i], x2[i], u[i])
        scale = ob.rate_scale(model, x1[i], x2[i])
        smax, smin = ob.singular_values(ja, scale)
        ratio[i] = smin / smax if smax > 0 else 0.0
        ranks[i] = ob.rank(ja, scale, args.rtol)
        a = np.array(ja) / np.array([[1.0], [scale], [scale * scale]])
        n = np.array(jn) / np.array([[1.0], [scale], [scale * scale]])
        diff[i] = float(np.max(np.abs(a - n)) / max(np.max(np.abs(a)), 1e-300))
    drops = np.flatnonzero(ranks < 2)
    # App. B's singular point, for contrast: the braking peak with the (B7) torque.
    x1p = float(np.median(x1)) if x1.size else 50.0
    x2p = ob.wheel_speed_at(x1p, -model.lambda_p)
    up = ob.b7_torque(model, x1p)
    peak_rank = ob.rank_at(model, x1p, x2p, up, args.rtol)
    peak_rank_off = ob.rank_at(model, x1p, x2p, up * 1.01, args.rtol)
    i_min = int(np.argmin(ratio)) if ratio.size else None
    report = {
        "scenario": doc.name,
        "points": int(x1.size),
        "rank2_points": int(np.sum(ranks == 2)),
        "rank_drops_at_s": [round(float(t[i]), 4) for i in drops[:50]],
        "min_sigma_ratio": float(ratio[i_min]) if i_min is not None else None,
        "min_sigma_ratio_at_s": float(t[i_min]) if i_min is not None else None,
        "max_rel_diff_numeric_vs_analytic": float(diff.max()) if diff.size else None,
        "peak_with_B7_input": {"x1_radps": x1p, "slip": -model.lambda_p, "u_nm": up, "rank": peak_rank,
                               "rank_with_u_1pct_off": peak_rank_off},  # fmt: skip
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{doc.name}: {report['rank2_points']} of {report['points']} points of the ABS-active run have rank 2; "
              f"rank drops at {len(drops)} points{(': ' + ', '.join(map(str, report['rank_drops_at_s'][:10])) + ' s') if len(drops) else ''}")  # fmt: skip
        if i_min is not None:
            print(f"smallest sigma_min/sigma_max {report['min_sigma_ratio']:.3g} at t = {report['min_sigma_ratio_at_s']:.3f} s; "
                  f"analytic vs numeric Jacobian: max relative difference {report['max_rel_diff_numeric_vs_analytic']:.2g}")  # fmt: skip
        print(f"at the mu peak (slip {-model.lambda_p:g}) with the (B7) input u = {up:.1f} N m: rank {peak_rank}; "
              f"with u 1 % off: rank {peak_rank_off}")  # fmt: skip
    return 0
