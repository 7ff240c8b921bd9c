"""config/foxglove-layout.json: what scripts/make_foxglove_layout.py writes, and every panel on a real channel."""

from __future__ import annotations

import json
import re
from pathlib import Path

from autoland.record.foxglove_layout import foxglove_layout
from autoland.record.schemas import DERIVED_SCHEMAS, FOXGLOVE_TOPICS

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "config" / "foxglove-layout.json"


def _leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def test_the_shipped_layout_is_the_generated_one():
    assert json.loads(LAYOUT.read_text(encoding="utf-8")) == foxglove_layout()


def test_every_panel_is_placed_and_every_topic_is_recorded():
    layout = foxglove_layout()
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    kinds = sorted(panel_id.split("!")[0] for panel_id in panels)
    assert kinds == ["3D", "Image", "Plot", "Plot", "Plot", "Plot", "RosOut", "StateTransitions"]
    text = json.dumps(layout)
    recorded = set(FOXGLOVE_TOPICS) | {"/" + name for name in DERIVED_SCHEMAS}
    topics = set(re.findall(r'"(/[a-z_/]+)(?:\.[a-z_]+(?:\[\d\])?)?"', text))
    topics -= {"/move_base_simple/goal", "/clicked_point", "/initialpose"}  # Foxglove's own publish defaults
    assert topics and topics <= recorded, topics - recorded
    image = panels["Image!camera"]["imageMode"]
    assert image["imageTopic"] == "/camera/bottom/video" and "/camera/bottom/annotations" in image["annotations"]
    plotted = [series["value"] for key, panel in panels.items() if key.startswith("Plot") for series in panel["paths"]]
    for axis, index in (("x", 0), ("y", 1), ("z", 2)):
        assert f"/estimate.position_g_m[{index}]" in plotted and f"/marker.position_g_m[{index}]" in plotted, axis
    assert "/estimate.yaw_rad" in plotted and "/navdata.yaw_rad" in plotted and "/marker.yaw_rad" in plotted
    assert panels["RosOut!log"]["topicToRender"] == "/log"
