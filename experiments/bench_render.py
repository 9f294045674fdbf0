"""Render time per frame: native resolution and 224 x 224, with and without the sensor models.

    python experiments/bench_render.py [--repeats 30]

Prints the median milliseconds of: RGB render, depth render, colour sensor model, depth noise model (and
the two models together), for each camera preset at its native size and at 224 x 224 (same lens, intrinsics
scaled), on the scene's first attempt under normal light.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import graspsim  # noqa: F401  (headless rendering set-up)
from graspsim.config import AttemptConfig
from graspsim.protocol.runner import attempt_rng
from graspsim.scene.scene import Scene
from graspsim.sensors.camera import CAMERAS, RGBDCamera
from graspsim.sensors.lowlight import ColourSensorModel
from graspsim.sensors.pipeline import depth_noise_model


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - t0))
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    scene = Scene(AttemptConfig())
    scene.reset(attempt_rng(0, 0), 0)
    rng = np.random.default_rng(0)
    header = f"{'camera':<22}{'size':>10}{'rgb ms':>9}{'depth ms':>10}{'colour model':>14}{'depth noise':>13}"
    print(f"{header}{'models':>8}{'total':>8}")
    for spec in CAMERAS.values():
        for size in (None, 224):
            s = spec if size is None else spec.resized(size, size)
            # timing depends on the pixel count: the scene's overhead camera rendered at this size
            cam = RGBDCamera(scene.model, "rgbd", s)
            rgb = cam.render_rgb(scene.data)
            depth = cam.render_depth(scene.data)
            t_rgb = median_ms(lambda c=cam: c.render_rgb(scene.data), args.repeats)
            t_depth = median_ms(lambda c=cam: c.render_depth(scene.data), args.repeats)
            colour = ColourSensorModel()
            noise = depth_noise_model(s)
            t_colour = median_ms(lambda c=colour, x=rgb: c.apply(x, rng), args.repeats)
            t_noise = median_ms(lambda n=noise, x=depth, K=s.K: n.apply(x, K, rng), args.repeats)
            models = t_colour + t_noise
            total = t_rgb + t_depth + models
            print(
                f"{spec.name:<22}{f'{s.width}x{s.height}':>10}{t_rgb:>9.1f}{t_depth:>10.1f}{t_colour:>14.1f}"
                f"{t_noise:>13.1f}{models:>8.1f}{total:>8.1f}"
            )
            cam.close()


if __name__ == "__main__":
    main()
