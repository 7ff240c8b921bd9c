"""CPU time per frame of the simulator's renderer and the detector over a descent (docs/vision.md).

    python scripts/render_detect_cost.py

A 110-frame descent from 1.3 m to 0.1 m, rendered with the drone's motion (0.3 m/s down, 0.2 rad/s
of yaw rate) when the renderer takes it, then detected; best of 5 of `time.process_time`.
"""

from __future__ import annotations

import inspect
import math
import time

import numpy as np

from autoland.frames import ground_from_body
from autoland.params import load_config
from autoland.sim.render import FloorRenderer
from autoland.vision.camera import CameraModel
from autoland.vision.detector import MarkerDetector


def main() -> None:
    config = load_config()
    renderer = FloorRenderer(CameraModel.from_params(config.camera), config.marker, config.sim.render)
    detector = MarkerDetector(config.marker, config.vision)
    rng = np.random.default_rng(0)
    takes_motion = "velocity_g_m_s" in inspect.signature(renderer.render).parameters
    poses = [
        (ground_from_body(0.03 * math.sin(i / 7), -0.02, 0.5 + 0.01 * i), np.array([0.05, 0.02, 1.3 - 0.011 * i]))
        for i in range(110)
    ]
    velocity, rates = np.array([0.1, 0.05, -0.3]), np.array([0.05, -0.05, 0.2])
    best_render = best_detect = math.inf
    for _ in range(5):
        frames = []
        start = time.process_time()
        for r_gb, position in poses:
            if takes_motion:
                frames.append(renderer.render(r_gb, position, rng, velocity, rates))
            else:
                frames.append(renderer.render(r_gb, position, rng))
        best_render = min(best_render, (time.process_time() - start) / len(poses) * 1000.0)
        start = time.process_time()
        for frame in frames:
            detector.detect(frame)
        best_detect = min(best_detect, (time.process_time() - start) / len(poses) * 1000.0)
    print(f"render {best_render:.2f} ms, detect {best_detect:.2f} ms per frame ({detector.detections} detections)")


if __name__ == "__main__":
    main()
