"""`graspsim render`: one scene drawn under several light levels, a contact sheet and the raw frames
(graspsim.studies.inspect); no grasp is run."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from graspsim.commands.common import writable_out
from graspsim.commands.flags import add_config_args, add_seed, config_from_flags, light_levels_arg

COMMANDS = (("render", "draw one scene under several light levels: a contact sheet and the raw frames"),)


def register(sub: Any) -> None:
    """The `render` subcommand."""
    render = sub.add_parser("render", description=COMMANDS[0][1])
    add_config_args(render, "render")
    add_seed(render, index=True)
    render.add_argument(
        "--lights",
        type=light_levels_arg,
        default="normal,A,B,C,D",
        help="comma-separated light levels, one column each",
    )
    render.add_argument("--out", required=True, help="directory for sheet.png and the raw frames")
    render.set_defaults(func=cmd_render)


def cmd_render(args: argparse.Namespace) -> int:
    from graspsim.protocol.rig import Rig
    from graspsim.sensors.camera import desk_scale_text
    from graspsim.studies.inspect import render_light_sheet

    config = config_from_flags(args)
    writable_out(Path(args.out), "--out", folder=True)
    perturbations = config.sensor.perturbations
    config = dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, perturbations=()))
    stats = render_light_sheet(Rig(config), args.seed, args.index, args.lights, args.out, perturbations)
    print(desk_scale_text(config.sensor.camera, config.resolved_mount))
    print(f"{'level':<8}{'mean':>8}{'noise':>8}{'gain':>7}{'depth valid':>13}")
    for row in stats:
        print(
            f"{row['level']:<8}{row['mean_brightness']:>8.1f}{row['noise']:>8.2f}{row['gain']:>7.1f}"
            f"{100 * row['depth_valid']:>12.1f}%"
        )
    print(f"wrote {Path(args.out) / 'sheet.png'}, rgb_<level>.png and depth_<level>.npy")
    return 0
