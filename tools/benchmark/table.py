"""The bench's report: headline figures, targets (pass/fail), a markdown table, ``bench.json``.

Every ratio is taken between figures of the same run (``suite.run``'s document); nothing is
compared with a remembered number. A target whose figures were not both measured is
reported as not checked (``pass`` None), never as passed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import dbc

# Targets (the lead's): ECU reaction p99 <= 5x the floor's and below the naive echo's;
# one ECU step <= 20 us; lockstep in one process >= 50x real time; plant jitter p99
# within 2x of cangen's; the ECU's reaction p99 with a UDS tester polling within 10 % of it without;
# the ECU's reaction p99 with SecOC (verifying two frames, authenticating its answer) within 1.5x
# of it without (issue 13).
REACTION_OVER_FLOOR_MAX = 5.0
SECOC_RATIO_MAX = 1.5
UDS_RATIO_MAX = 1.10
STEP_MAX_US = 20.0
INPROCESS_FACTOR_MIN = 50.0
JITTER_OVER_CANGEN_MAX = 2.0
PEERS = (("floor", "raw round trip (floor)"), ("naive", "naive echo"), ("ecu", "abs-ecu reaction"),
         ("ecu_secoc", "abs-ecu reaction with SecOC"))


def _get(doc: dict[str, Any], *keys: str) -> Any:
    for k in keys:
        if not isinstance(doc, dict) or doc.get(k) is None:
            return None
        doc = doc[k]
    return doc


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b is not None and b > 0 else None


def headline(doc: dict[str, Any]) -> dict[str, Any]:
    """The flat figures of ``bench.json`` (None where not measured)."""
    floor = _get(doc, "reaction", "floor", "stats", "p99_us")
    naive = _get(doc, "reaction", "naive", "stats", "p99_us")
    ecu = _get(doc, "reaction", "ecu", "stats", "p99_us")
    secoc = _get(doc, "reaction", "ecu_secoc", "stats", "p99_us")
    return {
        "raw_roundtrip_p99_us": floor,
        "naive_echo_p99_us": naive,
        "ecu_reaction_p99_us": ecu,
        "ecu_over_floor_p99": _ratio(ecu, floor),
        "ecu_over_naive_p99": _ratio(ecu, naive),
        "ecu_secoc_reaction_p99_us": secoc,
        "ecu_secoc_over_ecu_p99": _ratio(secoc, ecu),
        "ecu_uds_polled_over_alone_p99": _get(doc, "uds", "p99_ratio"),
        "ecu_step_us": _get(doc, "step_cost", "sliding", "cpu_mean_us"),  # the default feedback, CPU time
        "ecu_step_us_by_feedback": {k: v["cpu_mean_us"] for k, v in (doc.get("step_cost") or {}).items() if v},
        "lockstep_realtime_factor": _get(doc, "lockstep", "inprocess", "realtime_factor"),
        "lockstep_realtime_factor_pure": _get(doc, "lockstep", "inprocess_pure", "realtime_factor"),
        "plant_jitter_p99_us": _get(doc, "jitter", "plant", "cycle", "jitter_p99_us"),
        "cangen_jitter_p99_us": _get(doc, "jitter", "cangen", "cycle", "jitter_p99_us"),
    }


def _target(name: str, wanted: str, measured: str, ok: bool | None, why: str = "") -> dict[str, Any]:
    return {"target": name, "wanted": wanted, "measured": measured, "pass": ok, "note": why}


def _fmt(x: float | None, spec: str = ".0f", unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{format(x, spec)}{unit}"


def targets(doc: dict[str, Any], h: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per target, pass True/False, or None when its figures are missing."""
    rows = []
    ecu, floor, naive = h["ecu_reaction_p99_us"], h["raw_roundtrip_p99_us"], h["naive_echo_p99_us"]
    ratio = h["ecu_over_floor_p99"]
    rows.append(_target("ECU reaction p99 vs floor", f"<= {REACTION_OVER_FLOOR_MAX:g}x floor p99",
                        f"{_fmt(ratio, '.2f')}x ({_fmt(ecu)} / {_fmt(floor)} us)",
                        None if ratio is None else ratio <= REACTION_OVER_FLOOR_MAX))  # fmt: skip
    rows.append(_target("ECU reaction p99 vs naive echo", "< naive echo p99",
                        f"{_fmt(h['ecu_over_naive_p99'], '.2f')}x ({_fmt(ecu)} / {_fmt(naive)} us)",
                        None if ecu is None or naive is None else ecu < naive))  # fmt: skip
    secoc, sr = h["ecu_secoc_reaction_p99_us"], h["ecu_secoc_over_ecu_p99"]
    rows.append(_target("ECU reaction p99 with SecOC vs without", f"<= {SECOC_RATIO_MAX:g}x without",
                        f"{_fmt(sr, '.2f')}x ({_fmt(secoc)} / {_fmt(ecu)} us)",
                        None if sr is None else sr <= SECOC_RATIO_MAX,
                        "" if secoc is not None else _why(doc, "reaction:ecu_secoc")))  # fmt: skip
    for fb, cost in (doc.get("step_cost") or {}).items():
        if cost:
            rows.append(_target(f"one ECU step ({fb})", f"CPU mean <= {STEP_MAX_US:g} us",
                                f"{cost['cpu_mean_us']:.1f} us (wall mean {cost['mean_us']:.1f}, p99 {cost['p99_us']:.1f})",
                                cost["cpu_mean_us"] <= STEP_MAX_US))  # fmt: skip
    u = doc.get("uds")
    why = "" if u else _why(doc, "uds")
    rows.append(_target("ECU reaction p99 with a UDS tester polling every 10 ms", f"<= {UDS_RATIO_MAX:g}x without",
                        f"{_fmt(u and u['p99_ratio'], '.2f')}x ({_fmt(u and u['polled']['stats']['p99_us'])} / "
                        f"{_fmt(u and u['alone']['stats']['p99_us'])} us)",
                        None if not u or u["p99_ratio"] is None else u["p99_ratio"] <= UDS_RATIO_MAX, why))  # fmt: skip
    f = h["lockstep_realtime_factor"]
    rows.append(_target("lockstep in one process", f">= {INPROCESS_FACTOR_MIN:g}x real time", f"{_fmt(f, '.1f')}x",
                        None if f is None else f >= INPROCESS_FACTOR_MIN))  # fmt: skip
    pj, cj = h["plant_jitter_p99_us"], h["cangen_jitter_p99_us"]
    jr = _ratio(pj, cj)
    why = "" if cj is not None else ((doc.get("skipped") or {}).get("jitter:cangen") or "cangen not measured")
    rows.append(_target("plant jitter p99 vs cangen", f"<= {JITTER_OVER_CANGEN_MAX:g}x cangen p99",
                        f"{_fmt(jr, '.2f')}x ({_fmt(pj)} / {_fmt(cj)} us)",
                        None if jr is None else jr <= JITTER_OVER_CANGEN_MAX, why))  # fmt: skip
    return rows


def finish(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with its headline figures and targets added (flat keys first)."""
    h = headline(doc)
    return {**h, **doc, "targets": targets(doc, h)}


def _verdict(ok: bool | None) -> str:
    return "not checked" if ok is None else ("PASS" if ok else "FAIL")


def table(doc: dict[str, Any]) -> str:
    """The report as markdown: reactions, jitter, lockstep, step cost, profile, targets."""
    t, m = doc["transport"], doc["machine"]
    lines = [
        f"## abs-bench bench: {t['interface']} ({t['why']})",
        "",
        f"machine: {m['cpu_model']}, {m['cores']} cores, {m['python']}, {m['kernel']}, "
        f"{'inside the QEMU guest' if m['inside_guest'] else 'on the host'}; load average "
        f"{m.get('load_average_1_5_15')} at start, {m.get('load_average_at_end')} at the end; "
        f"native build: {m.get('native_build', 'unknown')}",
        f"driver: {doc['driver']}; {doc['frames']} periods per peer in {doc['sizes']['rounds']} round(s) "
        f"(floor, naive, ECU, ECU with SecOC in turn), each round after {doc['warmup']} warm-up periods; "
        f"sniffer: {doc['sniffer']}",
        "",
        "| reaction WheelSpeed -> answer [us] | n | p50 | p90 | p99 | p99.9 | max | unanswered |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for key, label in PEERS:
        r = _get(doc, "reaction", key)
        if r is None:
            lines.append(f"| {label} | - | - | - | - | - | - | {_why(doc, 'reaction:' + key)} |")
            continue
        s = r["stats"]
        lines.append(f"| {label}: {r['what']} | {s['n']} | {_fmt(s['p50_us'])} | {_fmt(s['p90_us'])} | "
                     f"{_fmt(s['p99_us'])} | {_fmt(s['p999_us'])} | {_fmt(s['max_us'])} | {r['unanswered']} |")  # fmt: skip
    lines += ["", f"p99 ratios, this run: ECU / floor {_fmt(doc['ecu_over_floor_p99'], '.2f')}x, "
                  f"ECU / naive {_fmt(doc['ecu_over_naive_p99'], '.2f')}x, "
                  f"ECU with SecOC / without {_fmt(doc.get('ecu_secoc_over_ecu_p99'), '.2f')}x", ""]  # fmt: skip
    u = doc.get("uds")
    if u:
        t = u["tester"]
        lines += ["| abs-ecu reaction [us], UDS | n | p50 | p90 | p99 | p99.9 | max | unanswered |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
        for key in ("alone", "polled"):
            r, st = u[key], u[key]["stats"]
            lines.append(f"| {r['what']} | {st['n']} | {_fmt(st['p50_us'])} | {_fmt(st['p90_us'])} | {_fmt(st['p99_us'])} | "
                         f"{_fmt(st['p999_us'])} | {_fmt(st['max_us'])} | {r['unanswered']} |")  # fmt: skip
        lines += ["", f"UDS tester: {t['reads']} reads, {t['negative']} negative, {t['failures']} failed, request to "
                      f"response p50 {_fmt(t['latency_p50_ms'], '.1f')} ms, p99 {_fmt(t['latency_p99_ms'], '.1f')} ms; "
                      f"p99 polled / alone {_fmt(u['p99_ratio'], '.2f')}x", ""]  # fmt: skip

    lines += [f"| cycle of WheelSpeed (0x{dbc.frame_id(dbc.WheelSpeed):03X}) at 1 ms [us] | frames | mean period | jitter p99 | jitter max | gaps |",
              "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for key, label in (("plant", "abs-plant --mode realtime (with abs-ecu)"), ("cangen", "cangen -g 1")):
        j = _get(doc, "jitter", key)
        if j is None:
            lines.append(f"| {label} | - | - | - | - | {_why(doc, 'jitter:' + key)} |")
            continue
        c = j["cycle"]
        lines.append(f"| {label} | {c['frames']} | {_fmt(c['mean_period_us'], '.1f')} | {_fmt(c['jitter_p99_us'])} | "
                     f"{_fmt(c['jitter_max_us'])} | {c['gaps']} |")  # fmt: skip

    secs = (doc.get("sizes") or {}).get("lockstep_seconds")
    span = f", first {secs:g} s" if secs else ""
    lines += ["", f"| lockstep (paper-fig5{span}) | periods | steps/s | x real time | loop wall [s] | median wall [s] "
                  "| whole run [s] |", "|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for key in ("cores", "inprocess", "inprocess_secoc", "inprocess_pure", "remote", "socketcan"):
        r = _get(doc, "lockstep", key)
        if r is None:
            lines.append(f"| {key} | - | - | - | - | - | {_why(doc, 'lockstep:' + key)} |")
            continue
        lines.append(f"| {key}: {r['what']} | {r['periods']} | {_fmt(r['steps_per_s'])} | "
                     f"{_fmt(r['realtime_factor'], '.1f')} | {_fmt(r['wall_s'], '.3f')} | "
                     f"{_fmt(r.get('median_wall_s'), '.3f')} | {_fmt(r['total_wall_s'], '.1f')} |")  # fmt: skip
    native_x = _ratio(_get(doc, "lockstep", "inprocess", "realtime_factor"),
                      _get(doc, "lockstep", "inprocess_pure", "realtime_factor"))  # fmt: skip
    if native_x is not None:
        lines.append(f"\nin process, mypyc build / plain Python, this run: {native_x:.2f}x")
    auth_x = _ratio(_get(doc, "lockstep", "inprocess", "realtime_factor"),
                    _get(doc, "lockstep", "inprocess_secoc", "realtime_factor"))  # fmt: skip
    if auth_x is not None:
        lines.append(f"in process, no SecOC / SecOC (the cost of authentication), this run: {auth_x:.2f}x")

    lines += ["", "| EcuCore.step [us] | scenario | calls | CPU mean | wall mean | p50 | p99 | max |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for fb, c in (doc.get("step_cost") or {}).items():
        if c:
            lines.append(f"| {fb} | {c['scenario']} | {c['calls']} | {c['cpu_mean_us']:.2f} | {c['mean_us']:.2f} | "
                         f"{c['p50_us']:.2f} | {c['p99_us']:.2f} | {c['max_us']:.0f} |")  # fmt: skip
    if not doc.get("step_cost"):
        lines.append(f"| - | | | | | | | {_why(doc, 'step_cost')} |")

    p = doc.get("frame_profile")
    if p:
        names = list(p["sections_mean_us"])
        lines += ["", f"ECU per period, in process on {p['transport']} ({p['periods']} periods: 2 frames in, "
                      f"{p['frames_sent_per_period']:.1f} out) [us]:", "",
                  "| | " + " | ".join(names) + " | sum |", "|---|" + "---:|" * (len(names) + 1),
                  "| mean | " + " | ".join(f"{p['sections_mean_us'][s]:.1f}" for s in names) + f" | {p['total_mean_us']:.1f} |",
                  "| p50 | " + " | ".join(f"{p['sections_p50_us'][s]:.1f}" for s in names) + " | |", "",
                  f"handle per period (both frames), p50 / p99: instrumented {p['handle_p50_us']:.1f} / "
                  f"{p['handle_p99_us']:.1f}, plain {p['plain_handle_p50_us']:.1f} / {p['plain_handle_p99_us']:.1f}; "
                  f"after {p['wait_s'] * 1e3:g} ms idle, p50: instrumented {p['after_wait_handle_p50_us']:.1f}, "
                  f"plain {p['plain_after_wait_handle_p50_us']:.1f}"]  # fmt: skip
        if p.get("build"):
            lines += ["", f"(measured on: {p['build']}"
                      + (f"; the same node in the mypyc build, plain handle p50 {p['compiled_plain_handle_p50_us']:.1f}"
                         if p.get("compiled_plain_handle_p50_us") is not None else "") + ")"]  # fmt: skip
        if p.get("hot_functions"):
            lines += ["", "| cProfile: function (plain node) | calls | own share | cumulative share |", "|---|---:|---:|---:|"]
            lines += [f"| {f['function']} | {f['calls']} | {f['own_share']:.0%} | {f['cumulative_share']:.0%} |"
                      for f in p["hot_functions"]]  # fmt: skip

    lines += ["", "| target | wanted | measured | verdict |", "|---|---|---|---|"]
    for row in doc["targets"]:
        note = f" ({row['note']})" if row["note"] else ""
        lines.append(f"| {row['target']} | {row['wanted']} | {row['measured']} | {_verdict(row['pass'])}{note} |")
    for name, err in (doc.get("errors") or {}).items():
        lines.append(f"\nERROR {name}: {err}")
    lines.append(f"\nwall time {doc['wall_s']:.0f} s")
    return "\n".join(lines)


def _why(doc: dict[str, Any], stage: str) -> str:
    return (doc.get("skipped") or {}).get(stage) or (doc.get("errors") or {}).get(stage) or "not run"


def write(doc: dict[str, Any], out: Path) -> Path:
    """``out/bench.json`` (NaN written as null)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bench.json"
    path.write_text(json.dumps(_clean(doc), indent=2) + "\n")
    return path


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x
