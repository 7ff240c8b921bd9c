"""The flight figure read in the field: each state keeps its colour in every flight, the top
view's distance is the info box's, the top view is zoomed on the marker."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from matplotlib.colors import to_hex

from autoland.control.states import State
from autoland.record.plot import STATE_COLORS, TOP_VIEW_MARKER_SIDES, flight_series, plot_flight, state_color
from autoland.record.reader import read_recording

DATA = Path(__file__).parent / "data"
FLIGHTS = ("clean.mcap", "marker_lost.mcap")


def test_every_state_has_its_own_colour():
    assert set(STATE_COLORS) == {state.value for state in State}
    assert len(set(STATE_COLORS.values())) == len(STATE_COLORS)
    assert state_color("TAKEOFF") != state_color("DONE")


def _span_colours(fig) -> dict[str, str]:
    """The state legend's colour of each state, as drawn."""
    legend = fig.legends[0]
    return {text.get_text(): to_hex(patch.get_facecolor()) for text, patch in
            zip(legend.get_texts(), legend.get_patches(), strict=True)}


@pytest.fixture(scope="module")
def figures():
    return {name: (read_recording(DATA / name), plot_flight(read_recording(DATA / name))) for name in FLIGHTS}


def test_a_state_has_the_same_colour_in_every_flight(figures):
    drawn = [_span_colours(fig) for _, fig in figures.values()]
    shared = set(drawn[0]) & set(drawn[1])
    assert {"TAKEOFF", "DONE"} <= shared
    for state in shared:
        assert drawn[0][state] == drawn[1][state] == STATE_COLORS[state]


def test_the_top_view_and_the_info_box_give_one_distance(figures):
    for recording, fig in figures.values():
        series = flight_series(recording)
        top = next(ax for ax in fig.axes if ax.get_label() == "top")
        info = next(ax for ax in fig.axes if ax.get_label() == "info")
        label = next(line.get_label() for line in top.get_lines() if line.get_gid() == "top_end")
        in_top = re.search(r"\(([\d.]+) cm from centre\)", label)
        in_info = re.search(r"final error: ([\d.]+) cm", info.texts[0].get_text())
        assert in_top and in_info and in_top.group(1) == in_info.group(1)
        summary = recording.values("summary")[-1][1]
        assert float(in_top.group(1)) == pytest.approx(summary["final_error_m"] * 100, abs=0.051)
        assert series.final_error_m == summary["final_error_m"]


def test_the_top_view_is_zoomed_on_the_marker_and_the_whole_path_is_an_inset(figures):
    for recording, fig in figures.values():
        series = flight_series(recording)
        top = next(ax for ax in fig.axes if ax.get_label() == "top")
        reach = max(TOP_VIEW_MARKER_SIDES * series.marker_size_m,
                    1.3 * max(abs(v) for v in series.end_xy))
        assert top.get_xlim() == pytest.approx((-reach, reach)) and top.get_ylim() == pytest.approx((-reach, reach))
        assert reach < 0.5  # the 1 m approach is not what sets the scale
        whole = [child for child in top.child_axes if child.get_label() == "top_whole"]
        assert whole and whole[0].get_lines()
