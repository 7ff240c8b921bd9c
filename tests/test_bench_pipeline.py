"""`autoland bench pipeline` on a tiny sample: a real stream, every stage timed, figures consistent."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from autoland.ardrone.h264 import H264Decoder
from autoland.ardrone.pave import PaveSplitter
from autoland.bench import pipeline
from autoland.cli import main
from autoland.params import load_config


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def stream(config):
    return pipeline.make_stream(config, 320, 240, 16, seed=1)


def test_stream_is_real_pave_h264_of_the_marker(config, stream):
    assert len(stream.reads) == len(stream.access_units) == len(stream.navdata) == 16
    splitter, decoder = PaveSplitter(), H264Decoder()
    images = []
    for reads in stream.reads:
        for chunk in reads:
            assert len(chunk) <= 1448
            for frame in splitter.feed(chunk):
                assert (frame.display_width, frame.display_height) == (320, 240)
                images.extend(decoder.decode(frame.payload))
    assert len(images) == 16 and images[0].shape == (240, 320) and splitter.resyncs == 0
    assert sum(len(n) for n in stream.navdata) >= 7  # 15 Hz navdata beside 30 fps video
    assert stream.t_s == sorted(stream.t_s)


def test_whole_pass_times_every_stage_and_sees_the_marker(config, stream):
    totals, stages, walls, fixes = pipeline.run_whole(config, stream)
    assert stages.shape == (16, len(pipeline.STAGES))
    assert np.all(stages >= 0) and np.array_equal(stages.sum(axis=1), totals)
    assert np.all(walls > 0)
    assert fixes >= 14  # the scripted pilot keeps the marker in view
    detect = stages[:, pipeline.STAGES.index("detect")]
    assert detect.sum() > stages[:, pipeline.STAGES.index("pave")].sum()


def test_report_figures_agree(config):
    result = pipeline.run_pipeline_bench(config, ((320, 240),), frames=12, rounds=2, seed=2)
    (size,) = result["sizes"]
    assert size["frames"] == 12 and size["rounds"] == 2
    assert size["ratio_median"] == pytest.approx(size["whole_ms_median"] / size["floor_ms_median"], rel=1e-2)
    assert size["fps"] == pytest.approx(1000 / size["whole_ms_mean"], rel=1e-2)
    assert sum(size["stage_share"].values()) == pytest.approx(1.0, abs=1e-3)
    assert size["floor_ms_median"] < size["whole_ms_median"]
    text = pipeline.markdown_report(result)
    assert "| 320×240 | 12 (" in text and "| detect |" in text and "| controller |" in text


def test_cli_writes_json_and_refuses_bad_sizes(tmp_path):
    out = tmp_path / "p.json"
    result = CliRunner().invoke(main, ["bench", "pipeline", "--frames", "6", "--rounds", "1", "--sizes", "320x240",
                                       "--json", str(out)])
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    assert document["sizes"][0]["width"] == 320 and document["machine"]["nproc"] >= 1
    assert set(document["sizes"][0]["stage_ms_median"]) == set(pipeline.STAGES)
    result = CliRunner().invoke(main, ["bench", "pipeline", "--sizes", "320x241"])
    assert (
        result.exit_code == 1
        and result.output.startswith("autoland: error: --sizes")
        and result.output.count("\n") == 1
    )
