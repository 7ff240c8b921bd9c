"""`autoland bench vision` on a small sample: structure and sanity, not the figures (docs/vision.md)."""

from __future__ import annotations

import json

from click.testing import CliRunner

from autoland.cli import main


def test_small_bench_writes_json_and_markdown(tmp_path):
    out_json, out_md = tmp_path / "v.json", tmp_path / "v.md"
    result = CliRunner().invoke(
        main,
        [
            "bench",
            "vision",
            "--frames",
            "4",
            "--marker-free",
            "4",
            "--solvers",
            "ippe_square,epnp",
            "--refinements",
            "subpix",
            "--json",
            str(out_json),
            "--markdown",
            str(out_md),
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(out_json.read_text())
    assert [b["band_m"] for b in data["bands"]] == [[0.2, 0.5], [0.5, 1.0], [1.0, 1.5], [1.5, 2.0]]
    rows = data["bands"][2]["results"]
    assert {(r["solver"], r["hint"]) for r in rows} == {
        (s, h) for s in ("ippe_square", "epnp") for h in ("none", "imu", "imu_tilt")
    }
    default = next(r for r in rows if (r["solver"], r["hint"]) == ("ippe_square", "imu_tilt"))
    assert default["visible"] == 4 and default["detected"] >= 3
    assert default["height_median_pct"] < 5.0  # a working pipeline, not a figure
    assert data["marker_free"] == {"frames": 4, "frames_with_configured_id": 0, "frames_with_any_id": 0}
    assert data["timing_ms"]["decode_median"] > 0 and data["timing_ms"]["detect_median"]["subpix"] > 0
    assert "### 1.0–1.5 m" in out_md.read_text() and "Acceptance" in result.output


def test_sweep_and_bad_options(tmp_path):
    runner = CliRunner()
    sweep = runner.invoke(main, ["bench", "vision", "--frames", "2", "--marker-free", "0", "--no-h264",
                                 "--vary", "min_marker_distance_rate=0.05,0.125"])
    assert sweep.exit_code == 0, sweep.output
    assert "vision.min_marker_distance_rate" in sweep.output and "| 0.125 |" in sweep.output
    bad = runner.invoke(main, ["bench", "vision", "--solvers", "magic"])
    assert bad.exit_code != 0 and "--solvers: expected a comma-separated subset" in bad.output
    bad = runner.invoke(main, ["bench", "vision", "--vary", "min_marker_distance_rate=-1"])
    assert bad.exit_code != 0 and "must be >= 0" in bad.output
