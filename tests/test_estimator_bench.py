"""`autoland bench estimator` with synthetic fixes and one seed (the rendered run is in docs/vision.md)."""

from __future__ import annotations

import json

from click.testing import CliRunner

from autoland.cli import main


def test_estimator_bench_reports_both_delay_handlings_and_the_drift(tmp_path):
    out = tmp_path / "e.json"
    result = CliRunner().invoke(
        main, ["bench", "estimator", "--fixes", "synthetic", "--seeds", "3", "--json", str(out)]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    rows = {(r["height_mode"], r["delay_compensation"]): r["mean"] for r in data["rows"]}
    assert set(rows) == {(m, a) for m in ("paper_eq23", "fused") for a in (True, False)}
    assert rows[("paper_eq23", True)]["rmse_seen_m"] < rows[("paper_eq23", False)]["rmse_seen_m"]
    assert len(data["dead_reckoning_10s"]) == 1 and data["dead_reckoning_10s"][0]["final_horizontal_m"] > 0
    assert "fused on arrival" in result.output and "Dead reckoning" in result.output
    bad = CliRunner().invoke(main, ["bench", "estimator", "--seeds", "x"])
    assert bad.exit_code != 0 and "--seeds" in bad.output
