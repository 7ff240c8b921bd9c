"""The Foxglove layout shipped as config/foxglove-layout.json (regenerate: scripts/make_foxglove_layout.py).

Left: the bottom camera with the marker annotations over it, and the 3D view (frame `ground`, the
marker frame G: the marker square, the drone's body following the estimate, its path, the touchdown).
Right: the paper's Figure 14, x, y, z and yaw against time, each with the IMU's value where navdata
has one (height, yaw), vision's fix and the estimate; under them the landing state machine's states
and the /log panel (transitions, the station's messages, the result).

The file is Foxglove's layout export format (`configById`, `layout`: a mosaic of panel ids), which
Foxglove's *Layouts > Import from file* and Lichtblick read.
"""

from __future__ import annotations

from typing import Any

from autoland.record.schemas import (
    ANNOTATIONS_TOPIC,
    CALIBRATION_TOPIC,
    LOG_TOPIC,
    SCENE_TOPIC,
    TF_TOPIC,
    VIDEO_TOPIC,
)

# Colours of the three sources, as in `autoland plot` (autoland/record/plot.py): IMU, vision, estimate.
_IMU, _VISION, _ESTIMATE = "#9e9e9e", "#ff7f0e", "#1f77b4"


def _series(path: str, label: str, color: str) -> dict[str, Any]:
    return {"value": path, "enabled": True, "timestampMethod": "receiveTime", "label": label, "color": color}


def _plot(title: str, series: list[dict[str, Any]]) -> dict[str, Any]:
    return {"paths": series, "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
            "legendDisplay": "floating", "showPlotValuesInLegend": False, "isSynced": True, "xAxisVal": "timestamp",
            "sidebarDimension": 240, "foxglovePanelTitle": title}


def _split(direction: str, first: Any, second: Any, percentage: float) -> dict[str, Any]:
    return {"direction": direction, "first": first, "second": second, "splitPercentage": percentage}


def foxglove_layout() -> dict[str, Any]:
    config: dict[str, Any] = {
        "Image!camera": {
            "cameraState": {"distance": 2, "perspective": True, "phi": 60, "target": [0, 0, 0],
                            "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1], "thetaOffset": 45,
                            "fovy": 45, "near": 0.01, "far": 100},
            "followMode": "follow-pose",
            "scene": {},
            "transforms": {},
            "topics": {},
            "layers": {},
            "publish": {"type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
                        "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5,
                        "poseEstimateYDeviation": 0.5, "poseEstimateThetaDeviation": 0.26179939},
            "imageMode": {"imageTopic": VIDEO_TOPIC, "calibrationTopic": CALIBRATION_TOPIC,
                          "annotations": {ANNOTATIONS_TOPIC: {"visible": True}}, "synchronize": False,
                          "rotation": 0, "flipHorizontal": False, "flipVertical": False},
            "foxglovePanelTitle": "bottom camera, marker outline, Figure 7 reference point",
        },
        "3D!scene": {
            "cameraState": {"distance": 3.5, "perspective": True, "phi": 55, "target": [0, 0, 0.5],
                            "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1], "thetaOffset": -60,
                            "fovy": 45, "near": 0.01, "far": 200},
            "followMode": "follow-none",
            "followTf": "ground",
            "scene": {"enableStats": False, "transforms": {"showLabel": True, "axisScale": 0.5}},
            "transforms": {"frame:vision_body": {"visible": True}, "frame:bottom_camera": {"visible": False}},
            "topics": {SCENE_TOPIC: {"visible": True}, TF_TOPIC: {"visible": True},
                       VIDEO_TOPIC: {"visible": False}, ANNOTATIONS_TOPIC: {"visible": False},
                       CALIBRATION_TOPIC: {"visible": True}},
            "layers": {"grid": {"visible": True, "frameLocked": True, "label": "Grid", "instanceId": "grid",
                                "layerId": "foxglove.Grid", "frameId": "ground", "size": 4, "divisions": 40,
                                "lineWidth": 1, "color": "#248eff66", "position": [0, 0, 0], "rotation": [0, 0, 0],
                                "order": 1}},
            "publish": {"type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
                        "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5,
                        "poseEstimateYDeviation": 0.5, "poseEstimateThetaDeviation": 0.26179939},
            "imageMode": {},
            "foxglovePanelTitle": "3D: marker frame G, drone, path, touchdown",
        },
        "Plot!x": _plot("x (m), frame G", [
            _series("/marker.position_g_m[0]", "vision", _VISION),
            _series("/estimate.position_g_m[0]", "estimate", _ESTIMATE),
        ]),
        "Plot!y": _plot("y (m), frame G", [
            _series("/marker.position_g_m[1]", "vision", _VISION),
            _series("/estimate.position_g_m[1]", "estimate", _ESTIMATE),
        ]),
        "Plot!z": _plot("z (m)", [
            _series("/navdata.height_m", "IMU (ultrasound)", _IMU),
            _series("/marker.position_g_m[2]", "vision", _VISION),
            _series("/estimate.position_g_m[2]", "estimate", _ESTIMATE),
        ]),
        "Plot!yaw": _plot("yaw (rad)", [
            _series("/navdata.yaw_rad", "IMU", _IMU),
            _series("/marker.yaw_rad", "vision", _VISION),
            _series("/estimate.yaw_rad", "estimate", _ESTIMATE),
        ]),
        "StateTransitions!state": {
            "paths": [{"value": "/control.state", "timestampMethod": "receiveTime", "label": "state"}],
            "isSynced": True, "showPoints": True, "foxglovePanelTitle": "landing state",
        },
        "RosOut!log": {"searchTerms": [], "minLogLevel": 1, "topicToRender": LOG_TOPIC,
                       "foxglovePanelTitle": "state log"},
    }
    plots = _split("column", _split("column", "Plot!x", "Plot!y", 50), _split("column", "Plot!z", "Plot!yaw", 50),
                   50)
    right = _split("column", plots, _split("column", "StateTransitions!state", "RosOut!log", 30), 68)
    left = _split("column", "Image!camera", "3D!scene", 50)
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _split("row", left, right, 50),
    }
