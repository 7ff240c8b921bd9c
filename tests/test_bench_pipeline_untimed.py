"""The untimed whole pass (the pipeline's headline time) runs the same pipeline as the stage-timed one."""

from __future__ import annotations

import numpy as np
import pytest

from autoland.bench import pipeline
from autoland.control import autopilot
from autoland.params import load_config


@pytest.fixture(scope="module")
def config():
    return load_config()


def test_untimed_pass_flies_the_same_pipeline_as_the_timed_one(config, monkeypatch):
    stream = pipeline.make_stream(config, 320, 240, 12, seed=3)

    timed_outputs = []
    original = autopilot.Autopilot.step

    def recording(self, now_s):
        output = original(self, now_s)
        timed_outputs.append(output)
        return output

    monkeypatch.setattr(autopilot.Autopilot, "step", recording)
    _, _, _, fixes = pipeline.run_whole(config, stream)
    monkeypatch.setattr(autopilot.Autopilot, "step", original)
    untimed_outputs = []
    totals = pipeline.run_whole_untimed(config, stream, outputs=untimed_outputs)
    assert fixes >= 10 and len(untimed_outputs) == len(timed_outputs) == 12
    assert untimed_outputs == timed_outputs  # every command, state and estimate-derived field
    assert totals.shape == (12,) and np.all(totals > 0)


def test_report_keeps_the_timed_totals_beside(config):
    result = pipeline.run_pipeline_bench(config, ((320, 240),), frames=10, rounds=2, seed=4)
    (size,) = result["sizes"]
    assert size["timed_ratio_median"] == pytest.approx(
        size["timed_whole_ms_median"] / size["floor_ms_median"], rel=1e-2
    )
    assert size["floor_ms_median"] < size["whole_ms_median"]
    assert "stages come from a pass with a timer around each" in pipeline.markdown_report(result)
