"""Trials aggregated per strategy: the JSON records, a Markdown table like the paper's Table 1, a plot.

Landing time, final error and yaw error are averaged over the *successful* landings, as the
paper's Table 1 does (rows 4 and 5: "average ... of successful landings"); the same figures over
every touchdown are in `details` and in the table's lower rows.
"""

from __future__ import annotations

from collections import Counter

from autoland.station.summary import percentile
from autoland.trials.cells import cm as _cm
from autoland.trials.cells import degrees as _deg
from autoland.trials.cells import hertz as _hz
from autoland.trials.cells import percent as _pct
from autoland.trials.cells import seconds as _s

# Sani, Shoaran & Karimian (2019), Table 1: 20 real landings with movement slicing.
PAPER_TABLE_1 = {
    "tests": 20,
    "successes": 17,
    "success_rate": 0.85,
    "landing_time_s_mean": 14.3,
    "final_error_m_mean": 0.029,
    "vision_hz": 24.0,
}

STRATEGY_KEYS = (
    "success_rate", "landing_time_s_mean", "landing_time_s_p95", "final_error_m_mean", "final_error_m_p95",
    "yaw_error_deg_mean", "vision_hz", "failures", "wall_s", "sim_speedup",
)


def _mean(values):
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def _r(value, digits):
    return None if value is None else round(float(value), digits)


def aggregate_strategy(records: list[dict]) -> tuple[dict, dict]:
    """(the per-strategy figures, further details) over one strategy's trial records."""
    outcomes = [r["outcome"] for r in records]
    n = len(records)
    good = [o for o in outcomes if o["success"]]
    touched = [o for o in outcomes if o["final_error_m"] is not None]
    wall = sum(r["wall_s"] for r in records)
    sim = sum(o["sim_time_s"] for o in outcomes)
    failures: Counter[str] = Counter(o["failure"] for o in outcomes if not o["success"])
    main = {
        "success_rate": _r(len(good) / n if n else None, 4),
        "landing_time_s_mean": _r(_mean(o["landing_time_s"] for o in good), 3),
        "landing_time_s_p95": _r(percentile([o["landing_time_s"] for o in good], 95), 3),
        "final_error_m_mean": _r(_mean(o["final_error_m"] for o in good), 4),
        "final_error_m_p95": _r(percentile([o["final_error_m"] for o in good], 95), 4),
        "yaw_error_deg_mean": _r(_mean(o["yaw_error_deg"] for o in good), 2),
        "vision_hz": _r(_mean(o["vision_hz"] for o in outcomes), 2),
        "failures": dict(sorted(failures.items(), key=lambda kv: (-kv[1], kv[0]))),
        "wall_s": _r(wall, 2),
        "sim_speedup": _r(sim / wall if wall > 0 else None, 2),
    }
    ignoring_yaw = [o for o in outcomes if o["success_ignoring_yaw"]]
    details = {
        "trials": n,
        "successes": len(good),
        "success_rate_ignoring_yaw": _r(len(ignoring_yaw) / n if n else None, 4),
        "yaw_error_deg_p95": _r(percentile([o["yaw_error_deg"] for o in good], 95), 2),
        "touchdowns": len(touched),
        "final_error_m_mean_all": _r(_mean(o["final_error_m"] for o in touched), 4),
        "final_error_m_p95_all": _r(percentile([o["final_error_m"] for o in touched], 95), 4),
        "yaw_error_deg_mean_all": _r(_mean(o["yaw_error_deg"] for o in touched), 2),
        "landing_time_s_mean_all": _r(_mean(o["landing_time_s"] for o in touched), 3),
        "landing_time_s_mean_ignoring_yaw": _r(_mean(o["landing_time_s"] for o in ignoring_yaw), 3),
        "final_error_m_mean_ignoring_yaw": _r(_mean(o["final_error_m"] for o in ignoring_yaw), 4),
        "sim_time_s": _r(sim, 1),
        "identification": aggregate_identification(records),
    }
    return main, details


def aggregate_identification(records: list[dict]) -> dict:
    """Per identified constant: the fraction of trials that identified it and the median |error|
    of the value used (identified or configured) against the simulated truth."""
    out: dict = {}
    names = sorted({name for r in records for name in r.get("identification", {})})
    for name in names:
        rows = [r["identification"][name] for r in records if name in r.get("identification", {})]
        errors = [abs(row["error"]) for row in rows if row["error"] is not None]
        relative = [abs(row["error"] / row["truth"]) for row in rows if row["error"] is not None and row["truth"]]
        identified = [row for row in rows if row["identified"]]
        out[name] = {
            "identified_fraction": _r(len(identified) / len(rows) if rows else None, 4),
            "error_median": _r(percentile(errors, 50), 5),
            "relative_error_median": _r(percentile(relative, 50), 4),
        }
    return out


def build_report(records: list[dict], strategies: tuple[str, ...], run: dict) -> dict:
    """The JSON document: `strategies`, `trials`, plus `details` and `run`."""
    by_strategy = {name: [r for r in records if r["strategy"] == name] for name in strategies}
    main, details = {}, {}
    for name, rs in by_strategy.items():
        main[name], details[name] = aggregate_strategy(rs)
    return {"strategies": main, "trials": records, "details": details, "run": run}


def strip_wall_times(records: list[dict]) -> list[dict]:
    """The records without their wall times: what must be identical across worker counts."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


# ---------------------------------------------------------------------------------- Markdown




def markdown_table(report: dict) -> str:
    """Table 1 of the paper, its column beside ours; then the figures the paper does not give."""
    names = list(report["strategies"])
    m, d = report["strategies"], report["details"]
    p = PAPER_TABLE_1
    header = "| # | Test topic | Paper (real, slicing) | " + " | ".join(f"`{n}`" for n in names) + " |"
    rule = "|---|---|---|" + "---|" * len(names)
    rows = [
        ("1", "The number of autolanding tests", f"{p['tests']}", [str(d[n]["trials"]) for n in names]),
        ("2", "The number of successful landings", f"{p['successes']}", [str(d[n]["successes"]) for n in names]),
        (
            "3",
            "The percentage of successful landings",
            _pct(p["success_rate"]),
            [_pct(m[n]["success_rate"]) for n in names],
        ),
        (
            "4",
            "The average time of successful landings",
            _s(p["landing_time_s_mean"]),
            [_s(m[n]["landing_time_s_mean"]) for n in names],
        ),
        (
            "5",
            "The average distance, camera centre to marker centre, after successful landing",
            _cm(p["final_error_m_mean"]),
            [_cm(m[n]["final_error_m_mean"]) for n in names],
        ),
        (
            "6",
            "The average frequency of processing of images",
            _hz(p["vision_hz"]),
            [_hz(m[n]["vision_hz"]) for n in names],
        ),
        ("", "p95 time of successful landings", "–", [_s(m[n]["landing_time_s_p95"]) for n in names]),
        ("", "p95 final error of successful landings", "–", [_cm(m[n]["final_error_m_p95"]) for n in names]),
        (
            "",
            "mean / p95 yaw error of successful landings",
            "–",
            [f"{_deg(m[n]['yaw_error_deg_mean'])} / {_deg(d[n]['yaw_error_deg_p95'])}" for n in names],
        ),
        ("", "success not counting the yaw error", "–", [_pct(d[n]["success_rate_ignoring_yaw"]) for n in names]),
        ("", "mean final error, every touchdown", "–", [_cm(d[n]["final_error_m_mean_all"]) for n in names]),
        ("", "p95 final error, every touchdown", "–", [_cm(d[n]["final_error_m_p95_all"]) for n in names]),
        ("", "mean yaw error, every touchdown", "–", [_deg(d[n]["yaw_error_deg_mean_all"]) for n in names]),
        ("", "failures", "3", [_failures(m[n]["failures"]) for n in names]),
        (
            "",
            "wall time (sum over workers) / simulated speed",
            "–",
            [f"{m[n]['wall_s']:.0f} s / ×{m[n]['sim_speedup']:.1f}" if m[n]["sim_speedup"] else "–" for n in names],
        ),
    ]
    lines = [header, rule]
    for number, topic, paper, ours in rows:
        lines.append(f"| {number} | {topic} | {paper} | " + " | ".join(ours) + " |")
    run = report.get("run", {})
    note = (
        f"\nSimulated lock-step landings, profile `{run.get('profile', '?')}`, seed {run.get('seed', '?')}; "
        "success = landed by the landing sequence with final error ≤ "
        f"{100 * run.get('success_error_m', 0.05):g} cm and yaw error ≤ {run.get('success_yaw_deg', 5.0):g}°. "
        "The paper's landings started 1 m and 90° from the marker at 1.3 m height.\n"
    )
    return "\n".join(lines) + "\n" + note


def _failures(failures: dict) -> str:
    if not failures:
        return "none"
    return "; ".join(f"{reason}: {count}" for reason, count in failures.items())


# ---------------------------------------------------------------------------------- plot


def plot_final_positions(report: dict, path: str, marker_size_m: float, success_error_m: float) -> None:
    """Where each strategy's trials touched down over the marker (camera centre, frame G)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    names = list(report["strategies"])
    columns = len(names)
    fig, axes = plt.subplots(1, columns, figsize=(3.2 * columns, 4.1), squeeze=False)
    limit_cm = 100 * max(2.5 * success_error_m, 1.2 * marker_size_m)
    for ax, name in zip(axes[0], names, strict=True):
        half = 100 * marker_size_m / 2
        ax.add_patch(Rectangle((-half, -half), 2 * half, 2 * half, fill=False, color="0.2", lw=1.2, label="marker"))
        ax.add_patch(Circle((0, 0), 100 * success_error_m, fill=False, color="tab:green", ls="--", lw=1,
                            label=f"{100 * success_error_m:g} cm"))
        records = [r for r in report["trials"] if r["strategy"] == name and r["outcome"]["final_position_g_m"]]
        groups = (
            (lambda o: o["success"], "tab:blue", "success"),
            (lambda o: not o["success"] and o["success_ignoring_yaw"], "tab:orange", "yaw error only"),
            (lambda o: not o["success_ignoring_yaw"], "tab:red", "failure"),
        )
        for member, colour, label in groups:
            pts = [r["outcome"]["final_position_g_m"] for r in records if member(r["outcome"])]
            inside = [(100 * x, 100 * y) for x, y in pts if abs(100 * x) <= limit_cm and abs(100 * y) <= limit_cm]
            if inside:
                xs, ys = zip(*inside, strict=True)
                ax.scatter(xs, ys, s=9, color=colour, alpha=0.7, label=label)
        outside = sum(1 for r in records if max(abs(v) for v in r["outcome"]["final_position_g_m"]) * 100 > limit_cm)
        rate = report["strategies"][name]["success_rate"]
        title = f"{name}: {100 * rate:.0f} % success" if rate is not None else name
        if outside:
            title += f"\n({outside} beyond the frame)"
        ax.set_title(title, fontsize=9)
        ax.set_xlim(-limit_cm, limit_cm)
        ax.set_ylim(-limit_cm, limit_cm)
        ax.set_aspect("equal")
        ax.set_xlabel("x_G (cm)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y_G (cm)")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="0.2", lw=1.2, label="marker"),
               Line2D([], [], color="tab:green", ls="--", lw=1, label=f"{100 * success_error_m:g} cm")]
    handles += [Line2D([], [], marker="o", ls="", color=colour, label=label) for _, colour, label in groups]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle("Final camera-centre positions over the marker", fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.savefig(path, dpi=120)
    plt.close(fig)
