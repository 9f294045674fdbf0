"""At what scale was the authors' Cornell GR-ConvNet trained?  Measured on the network (issue 26, item 4).

Neither reference code states the training images' metres per pixel: Cornell's Kinect v1 looked down from a height
that varies between scenes, and training zoomed every crop by 0.5-1.0 (skumra/robotic-grasping, grasp_data.py
random_zoom).  This sweeps the feed's `scale` (millimetres of desk per network pixel) over the probe bars of
graspsim.feed_check (bars of known width, 30-50 mm) and records, per scale, how many grasps land on the bars, their
angle error and the median ratio of predicted opening to bar width; with --attempts N it also runs household30 at
each scale (seed 0, through `graspsim run`) for the physical curve.  Writes experiments/results/feed-scale/: the
table (README.md), the curve (curve.png) and the numbers (scale.json).

    .venv/bin/python experiments/feed_scale.py [--attempts 100] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXTERNAL = ROOT.parent / "shared" / "external" / "grconvnet-cornell-rgbd-ch16" / "epoch_17_iou_0.96"
OUT = ROOT / "experiments" / "results" / "feed-scale"
SCALES_MM = (0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.39, 1.6, 1.8, 2.0, 2.4, 2.7)


def probe_curve() -> list[dict[str, float]]:
    """On-bar count, angle error and width ratio of the authors' network at each scale, on the probe bars."""
    from graspsim.config import AttemptConfig
    from graspsim.feed_check import bar_probes, measure
    from graspsim.policy import PolicyRef, load_policy

    policy = load_policy(PolicyRef("grconvnet", (("checkpoint", str(EXTERNAL)), ("profile", "grconvnet-cornell"))))
    probes = bar_probes(AttemptConfig())
    rows = []
    for scale in SCALES_MM:
        report = measure(policy, probes, scale_mm=scale)
        widths_m = [g.width_ratio * p.width_m for g, p in zip(report.grasps, probes, strict=True) if g.on_bar]
        rows.append(
            {
                "scale_mm": scale,
                "on_bar": report.on_bar,
                "angle_error_deg": round(report.angle_error(), 1),
                "width_ratio": round(report.width_ratio, 2),
                "opening_mm": round(1000 * float(np.median(widths_m)), 1) if widths_m else None,
            }
        )
        print(rows[-1], flush=True)
    return rows


def physical_curve(attempts: int, workers: int) -> dict[float, dict[str, float]]:
    """household30, seed 0, `attempts` attempts at each scale through the documented route."""
    out: dict[float, dict[str, float]] = {}
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    with tempfile.TemporaryDirectory() as tmp:
        for scale in SCALES_MM:
            run_dir = Path(tmp) / f"scale-{scale}"
            command = [
                sys.executable, "-m", "graspsim", "run", "--policy", "grconvnet",
                "--policy-arg", f"checkpoint={EXTERNAL}", "--policy-arg", "profile=grconvnet-cornell",
                "--policy-arg", f"scale={scale}", "--objects", "household30", "--attempts", str(attempts),
                "--seed", "0", "--workers", str(workers), "--out", str(run_dir),
            ]  # fmt: skip
            subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL)
            summary = json.loads((run_dir / "summary.json").read_text())
            out[scale] = {"rate": summary["success_rate"], "ci95": summary["ci95"], "outcomes": summary["outcomes"]}
            print(scale, summary["successes"], "/", summary["attempts"], flush=True)
    return out


def plot(rows: list[dict[str, float]], physical: dict[float, dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scales = [r["scale_mm"] for r in rows]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.plot(scales, [r["width_ratio"] for r in rows], "o-", label="predicted opening / bar width (probe bars)")
    ax.axhline(1.0, color="grey", lw=0.8, ls=":")
    from graspsim.feeding import CORNELL_SCALE_MM

    ax.axvline(1000 * 0.70 / 504, color="grey", lw=0.8, ls="--", label="femto_w's own pixels (1.39 mm)")
    ax.axvline(
        CORNELL_SCALE_MM, color="tab:red", lw=0.8, ls="--", label=f"the profile's scale ({CORNELL_SCALE_MM:g} mm)"
    )
    ax.set_xlabel("scale fed: mm of desk per network pixel")
    ax.set_ylabel("opening / bar width")
    if physical:
        twin = ax.twinx()
        xs = sorted(physical)
        rate = [100 * physical[s]["rate"] for s in xs]
        low = [100 * physical[s]["ci95"][0] for s in xs]
        high = [100 * physical[s]["ci95"][1] for s in xs]
        twin.plot(xs, rate, "s-", color="tab:green", label="household30 success (%)")
        twin.fill_between(xs, low, high, color="tab:green", alpha=0.15)
        twin.set_ylabel("success %", color="tab:green")
        twin.set_ylim(0, 100)
        twin.legend(loc="lower right", fontsize=8)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("The authors' Cornell GR-ConvNet against the scale it is fed at")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=0, help="household30 attempts per scale (0: probes only)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--replot", action="store_true", help="redraw curve.png from scale.json, running nothing")
    args = parser.parse_args()
    if args.replot:
        found = json.loads((OUT / "scale.json").read_text())
        plot(found["probes"], {float(k): v for k, v in found["physical"].items()}, OUT / "curve.png")
        return
    if not EXTERNAL.is_file():
        sys.exit(f"the authors' network is not at {EXTERNAL}")
    OUT.mkdir(parents=True, exist_ok=True)
    rows = probe_curve()
    physical = physical_curve(args.attempts, args.workers) if args.attempts else {}
    (OUT / "scale.json").write_text(json.dumps({"probes": rows, "physical": physical}, indent=1) + "\n")
    plot(rows, physical, OUT / "curve.png")
    lines = [
        "| scale (mm/px) | grasps on the 8 bars | median angle error | opening / bar width | opening | household30 |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        ph = physical.get(r["scale_mm"])
        rate = f"{100 * ph['rate']:.0f} % ({100 * ph['ci95'][0]:.0f}-{100 * ph['ci95'][1]:.0f})" if ph else ""
        lines.append(
            f"| {r['scale_mm']:g} | {r['on_bar']} | {r['angle_error_deg']:g} deg | {r['width_ratio']:.2f} |"
            f" {r['opening_mm']} mm | {rate} |"
        )
    (OUT / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
