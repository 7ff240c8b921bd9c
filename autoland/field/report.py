"""The paper's Table 1 over a field campaign's measured flights, per config variant, beside what
the lock-step trials predict for the same config; and a scatter of the touchdowns.

A flight is a *success* by the one on-marker verdict (control.outcome, `on_marker_verdict`, the
criteria `autoland fly` and `autoland trials` judge by): the landing sequence touched down (the
summary's `result` is "landed") and the *measured* distance and yaw are within the criteria. As in
the paper's Table 1 (and autoland/trials/report.py), the landing time, distance and yaw are
averaged over the successful landings. The landing time is the summary's `duration_s` (the start
of the approach to the touchdown the station saw). Flights with no measurement are listed as
unmeasured and left out of every figure.

Flights are grouped by their effective config (config.yaml of each flight folder) and by whether a
simulated drone flew them; each group, a *variant*, is named by its difference from the first
one's config (`control.predictive.kp: 1.0 -> 1.2`), the first one being `base`.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from autoland.control.outcome import OutcomeParams, on_marker_verdict
from autoland.field.campaign import CampaignFlight
from autoland.params import load_config
from autoland.station.summary import percentile
from autoland.trials.cells import cm as _cm
from autoland.trials.cells import degrees as _deg
from autoland.trials.cells import hertz as _hz
from autoland.trials.cells import percent as _pct
from autoland.trials.cells import seconds as _s
from autoland.trials.report import PAPER_TABLE_1, aggregate_strategy
from autoland.trials.runner import run_trials

BASE_NAME = "base"


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def _r(value, digits: int) -> float | None:
    return None if value is None else round(float(value), digits)


# ---------------------------------------------------------------------------------- variants


def flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"control": {"kp": 1}} -> {"control.kp": 1}; lists stay values."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def config_difference(base: Mapping[str, Any], other: Mapping[str, Any]) -> list[str]:
    """Each key whose value differs, `key: base -> other` (JSON values; `absent` for a missing key)."""
    flat_base, flat_other = flatten(base), flatten(other)
    lines = []
    for key in sorted(set(flat_base) | set(flat_other)):
        old, new = flat_base.get(key, _ABSENT), flat_other.get(key, _ABSENT)
        if old != new:
            lines.append(f"{key}: {_show(old)} -> {_show(new)}")
    return lines


_ABSENT = object()


def _show(value: Any) -> str:
    return "absent" if value is _ABSENT else json.dumps(value)


@dataclass
class Variant:
    index: int  # 1, 2 ... in order of first flight
    config: dict[str, Any]
    simulated: bool
    difference: list[str]  # from the first variant's config
    flights: list[CampaignFlight]

    @property
    def name(self) -> str:
        return "; ".join(self.difference) if self.difference else BASE_NAME

    @property
    def strategy(self) -> str | None:
        control = self.config.get("control")
        return control.get("strategy") if isinstance(control, dict) else None


def group_variants(flights: list[CampaignFlight]) -> list[Variant]:
    """Flights grouped by (effective config, simulated), in order of each group's first flight."""
    groups: dict[tuple[str, bool], Variant] = {}
    for flight in flights:
        key = (json.dumps(flight.config, sort_keys=True), flight.simulated)
        if key not in groups:
            base = next(iter(groups.values())).config if groups else flight.config
            groups[key] = Variant(len(groups) + 1, flight.config, flight.simulated,
                                  config_difference(base, flight.config), [])
        groups[key].flights.append(flight)
    return list(groups.values())


# ---------------------------------------------------------------------------------- flights


def judge_flight(flight: CampaignFlight, criteria: OutcomeParams) -> tuple[bool | None, str | None]:
    """(success, failure reason) by the measurement; (None, None) when it has none."""
    measurement = flight.measurement
    if measurement is None:
        return None, None
    result = flight.summary.get("result")
    if result is None:  # a summary without `result`: `landed` says whether the sequence touched down
        result = "landed" if flight.summary.get("landed") else "no result"
    if result != "landed":
        return False, str(result)
    close, aligned = on_marker_verdict(measurement.distance_m, measurement.yaw_deg, criteria)
    if close and aligned:
        return True, None
    if close:
        return False, f"yaw error > {criteria.on_marker_yaw_deg:g} deg"
    return False, f"final error > {100 * criteria.on_marker_error_m:g} cm"


def flight_record(flight: CampaignFlight, variant: int, criteria: OutcomeParams) -> dict[str, Any]:
    success, failure = judge_flight(flight, criteria)
    summary, measurement = flight.summary, flight.measurement
    return {
        "flight": flight.name,
        "variant": variant,
        "simulated": flight.simulated,
        "recording": None if flight.recording is None else str(flight.recording),
        "measured": measurement is not None,
        "measurement": None if measurement is None else measurement.to_dict(),
        "result": summary.get("result"),
        "success": success,
        "failure": failure,
        "landing_time_s": summary.get("duration_s"),
        "final_error_m": None if measurement is None else _r(measurement.distance_m, 4),
        "yaw_error_deg": None if measurement is None else _r(abs(measurement.yaw_deg), 2),
        "vision_hz": summary.get("vision_hz"),
        # What the station believed (its estimate) beside the measurement.
        "station_on_marker": bool(summary.get("on_marker")),
        "estimated_final_error_m": summary.get("final_error_m"),
    }


def aggregate_measured(records: list[dict]) -> dict[str, Any]:
    """Table 1's figures over one variant's measured flights (records of `flight_record`)."""
    measured = [r for r in records if r["measured"]]
    good = [r for r in measured if r["success"]]
    n = len(measured)
    failures: Counter[str] = Counter(r["failure"] for r in measured if not r["success"])
    return {
        "tests": n,
        "successes": len(good),
        "success_rate": _r(len(good) / n if n else None, 4),
        "landing_time_s_mean": _r(_mean(r["landing_time_s"] for r in good), 3),
        "final_error_m_mean": _r(_mean(r["final_error_m"] for r in good), 4),
        "final_error_m_p95": _r(percentile([r["final_error_m"] for r in good], 95), 4),
        "yaw_error_deg_mean": _r(_mean(r["yaw_error_deg"] for r in good), 2),
        "vision_hz": _r(_mean(r["vision_hz"] for r in measured), 2),
        "final_error_m_mean_all": _r(_mean(r["final_error_m"] for r in measured), 4),
        "station_agreed": sum(1 for r in measured if r["station_on_marker"] == bool(r["success"])),
        "failures": dict(sorted(failures.items(), key=lambda kv: (-kv[1], kv[0]))),
    }


# ---------------------------------------------------------------------------------- prediction


def variant_config(variant: Variant, criteria: OutcomeParams):
    """The AutolandConfig of a variant, judged by the report's criteria."""
    config = load_config(base=variant.config, base_name=f"{variant.flights[0].folder}/config.yaml")
    control = dataclasses.replace(config.control, outcome=criteria)
    return dataclasses.replace(config, control=control)


def predict(variant: Variant, criteria: OutcomeParams, *, trials: int, seed: int, profile: str = "default",
            workers: int = 1, on_result: Callable[[dict], None] | None = None) -> dict[str, Any]:
    """What `autoland trials` gives for the variant's config and strategy: its Table 1 figures."""
    config = variant_config(variant, criteria)
    strategy = config.control.strategy
    records = run_trials(config, (strategy,), trials, seed=seed, profile=profile, workers=workers,
                         on_result=on_result)
    main, details = aggregate_strategy(records)
    outcomes = [r["outcome"] for r in records]
    return {
        "trials": details["trials"],
        "strategy": strategy,
        "seed": seed,
        "profile": profile,
        "successes": details["successes"],
        "success_rate": main["success_rate"],
        "landing_time_s_mean": main["landing_time_s_mean"],
        "final_error_m_mean": main["final_error_m_mean"],
        "yaw_error_deg_mean": main["yaw_error_deg_mean"],
        "vision_hz": main["vision_hz"],
        "final_error_m_mean_all": details["final_error_m_mean_all"],
        "failures": main["failures"],
        # For the scatter: each trial's (distance, yaw) at touchdown and its verdict.
        "touchdowns": [[o["final_error_m"], o["yaw_error_deg"], o["success"]] for o in outcomes
                       if o["final_error_m"] is not None and o["yaw_error_deg"] is not None],
    }


# ---------------------------------------------------------------------------------- the report


def build_field_report(flights: list[CampaignFlight], criteria: OutcomeParams, *,
                       predictions: Mapping[int, dict] | None = None, run: Mapping[str, Any] | None = None) -> dict:
    """The JSON document: `variants` (each with `measured` and `predicted` figures), `flights`,
    `unmeasured`, `criteria`, `run`. `predictions` by variant index (from `predict`)."""
    variants = group_variants(flights)
    records = []
    out_variants = []
    for variant in variants:
        mine = [flight_record(f, variant.index, criteria) for f in variant.flights]
        records.extend(mine)
        out_variants.append({
            "index": variant.index,
            "name": variant.name,
            "difference": variant.difference,
            "simulated": variant.simulated,
            "strategy": variant.strategy,
            "flights": [f.name for f in variant.flights],
            "measured": aggregate_measured(mine),
            "predicted": (predictions or {}).get(variant.index),
        })
    records.sort(key=lambda r: r["flight"])
    return {
        "variants": out_variants,
        "flights": records,
        "unmeasured": [r["flight"] for r in records if not r["measured"]],
        "criteria": {"on_marker_error_m": criteria.on_marker_error_m, "on_marker_yaw_deg": criteria.on_marker_yaw_deg},
        "run": dict(run or {}),
    }


# ---------------------------------------------------------------------------------- Markdown




def _count(v):
    return "–" if v is None else str(v)


def _failures(failures: Mapping[str, int] | None) -> str:
    if failures is None:
        return "–"
    if not failures:
        return "none"
    return "; ".join(f"{reason}: {count}" for reason, count in failures.items())


def variant_label(variant: Mapping[str, Any]) -> str:
    return f"V{variant['index']}" + (" (sim)" if variant["simulated"] else "")


def markdown_field_table(report: Mapping[str, Any]) -> str:
    """Table 1: the paper's column, then per variant its measured flights and the trials' prediction."""
    variants = report["variants"]
    p = PAPER_TABLE_1
    header = "| # | Test topic | Paper (real, slicing) | " + " | ".join(
        f"{variant_label(v)} flown | {variant_label(v)} predicted" for v in variants) + " |"
    rule = "|---|---|---|" + "---|---|" * len(variants)

    def cells(fmt, key):
        out = []
        for v in variants:
            predicted = v["predicted"]
            out += [fmt(v["measured"][key]), "–" if predicted is None else fmt(predicted[key])]
        return out

    def agreed(v):
        m = v["measured"]
        return [f"{m['station_agreed']} of {m['tests']}" if m["tests"] else "–", "–"]

    rows = [
        ("1", "The number of autolanding tests", str(p["tests"]),
         [c for v in variants for c in (str(v["measured"]["tests"]),
                                        "–" if v["predicted"] is None else str(v["predicted"]["trials"]))]),
        ("2", "The number of successful landings", str(p["successes"]), cells(_count, "successes")),
        ("3", "The percentage of successful landings", _pct(p["success_rate"]), cells(_pct, "success_rate")),
        ("4", "The average time of successful landings", _s(p["landing_time_s_mean"]),
         cells(_s, "landing_time_s_mean")),
        ("5", "The average distance, camera centre to marker centre, after successful landing",
         _cm(p["final_error_m_mean"]), cells(_cm, "final_error_m_mean")),
        ("6", "The average frequency of processing of images", _hz(p["vision_hz"]), cells(_hz, "vision_hz")),
        ("", "mean yaw error of successful landings", "–", cells(_deg, "yaw_error_deg_mean")),
        ("", "mean distance, every measured touchdown", "–", cells(_cm, "final_error_m_mean_all")),
        ("", "the station's own verdict agreed with the measurement", "–", [c for v in variants for c in agreed(v)]),
        ("", "failures", "3", cells(_failures, "failures")),
    ]
    lines = [header, rule]
    for number, topic, paper, ours in rows:
        lines.append(f"| {number} | {topic} | {paper} | " + " | ".join(ours) + " |")
    lines.append("")
    for v in variants:
        predicted = v["predicted"]
        prediction = ("not predicted" if predicted is None else
                      f"predicted by {predicted['trials']} lock-step trials, profile `{predicted['profile']}`, "
                      f"seed {predicted['seed']}")
        lines.append(f"- {variant_label(v)} `{v['name']}` (strategy `{v['strategy']}`"
                     f"{', a simulated drone' if v['simulated'] else ''}): {', '.join(v['flights'])}; {prediction}")
    if report["unmeasured"]:
        lines.append(f"- unmeasured, left out of the table: {', '.join(report['unmeasured'])} "
                     "(`autoland field measure FLIGHT.mcap --distance-cm X --yaw-deg Y`)")
    c = report["criteria"]
    lines.append(f"\nSuccess = the landing sequence touched down and the measured distance is ≤ "
                 f"{100 * c['on_marker_error_m']:g} cm and the yaw error ≤ {c['on_marker_yaw_deg']:g}° "
                 "(control.outcome); time, distance and yaw are means over the successful landings.")
    return "\n".join(lines) + "\n"


def summary_line(report: Mapping[str, Any]) -> str:
    """One line per variant, for the terminal after the table is written elsewhere."""
    parts = []
    for v in report["variants"]:
        m = v["measured"]
        parts.append(f"{variant_label(v)}: {m['successes']}/{m['tests']} on the marker")
    return "; ".join(parts)


# ---------------------------------------------------------------------------------- plot


def plot_touchdowns(report: Mapping[str, Any], path: str) -> None:
    """Each variant's touchdowns, distance against yaw error: measured flights (filled) and the
    trials' prediction (hollow), the success box of control.outcome dashed."""
    import matplotlib  # heavy, only when a plot is asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    variants = report["variants"]
    criteria = report["criteria"]
    box_cm, box_deg = 100 * criteria["on_marker_error_m"], criteria["on_marker_yaw_deg"]
    fig, axes = plt.subplots(1, max(1, len(variants)), figsize=(3.4 * max(1, len(variants)), 4.0), squeeze=False)
    flights = {r["flight"]: r for r in report["flights"]}
    for ax, v in zip(axes[0], variants, strict=False):
        measured = [flights[name] for name in v["flights"] if flights[name]["measured"]]
        predicted = (v["predicted"] or {}).get("touchdowns", [])
        points = [(100 * d, y) for d, y, _ in predicted] + [(100 * r["final_error_m"], r["yaw_error_deg"])
                                                            for r in measured]
        x_max = max([2.5 * box_cm] + [x * 1.1 for x, _ in points])
        y_max = max([2.5 * box_deg] + [y * 1.1 for _, y in points])
        ax.add_patch(Rectangle((0, 0), box_cm, box_deg, fill=False, color="tab:green", ls="--", lw=1))
        for good, colour in ((True, "tab:blue"), (False, "tab:red")):
            pts = [(100 * d, y) for d, y, ok in predicted if bool(ok) == good]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.scatter(xs, ys, s=16, facecolors="none", edgecolors=colour, alpha=0.5, lw=0.8)
            pts = [(100 * r["final_error_m"], r["yaw_error_deg"]) for r in measured if bool(r["success"]) == good]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.scatter(xs, ys, s=30, color=colour, edgecolors="black", lw=0.5, zorder=3)
        m = v["measured"]
        title = f"{variant_label(v)}: {m['successes']}/{m['tests']} on the marker"
        name = v["name"] if len(v["name"]) <= 40 else v["name"][:37] + "..."
        ax.set_title(f"{title}\n{name}", fontsize=8)
        ax.set_xlim(-0.02 * x_max, x_max)  # a touchdown at 0 stays visible
        ax.set_ylim(-0.02 * y_max, y_max)
        ax.set_xlabel("distance, camera centre to marker (cm)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("yaw error (deg)")
    handles = [
        Line2D([], [], color="tab:green", ls="--", lw=1, label=f"success: ≤ {box_cm:g} cm, ≤ {box_deg:g}°"),
        Line2D([], [], marker="o", ls="", color="tab:blue", markeredgecolor="black", label="flown, success"),
        Line2D([], [], marker="o", ls="", color="tab:red", markeredgecolor="black", label="flown, failure"),
        Line2D([], [], marker="o", ls="", markerfacecolor="none", color="0.4", label="predicted (trials)"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=7, frameon=False)
    fig.suptitle("Field campaign: measured touchdowns", fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 0.95))
    fig.savefig(path, dpi=120)
    plt.close(fig)
