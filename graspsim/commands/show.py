"""`graspsim show`: one attempt drawn as side-camera frames (a strip), or filmed: of a finished run (show RUN_DIR
--index N, its config and policy from run.json) or from the flags (graspsim.studies.inspect)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from graspsim.commands.common import checked_policy, image_path, video_path, writable_out
from graspsim.commands.flags import (
    add_config_args,
    add_policy_args,
    add_video_speed,
    attempt_index_arg,
    config_from_flags,
    non_negative_int_arg,
    policy_ref,
)
from graspsim.errors import SpecError

COMMANDS = (
    ("show", "draw one attempt as side-camera frames: of a finished run (show RUN_DIR --index N) or from flags"),
)


def register(sub: Any) -> None:
    """The `show` subcommand."""
    show = sub.add_parser("show", description=COMMANDS[0][1])
    show.add_argument(
        "run_dir",
        nargs="?",
        default=None,
        metavar="RUN_DIR",
        help="a run directory: its run.json gives the config, policy and seed (no other flags needed)",
    )
    before = len(show._actions)
    add_policy_args(show, "oracle")
    add_config_args(show, "show")
    show.add_argument(
        "--seed", type=non_negative_int_arg, default=0, metavar="N", help="protocol seed (with RUN_DIR: the run's)"
    )
    run_flags = show._actions[before:]  # what RUN_DIR's run.json decides: giving one of these with it is refused
    show.add_argument(
        "--index", type=attempt_index_arg, default=0, metavar="I", help="which attempt of the seed (0 is the first)"
    )
    show.add_argument(
        "--out",
        default=None,
        help="PNG file, or a folder for attempt-SEED-INDEX.png; default with RUN_DIR: RUN_DIR itself",
    )
    show.add_argument(
        "--video",
        default=None,
        metavar="FILE.mp4",
        help="write the attempt's video here (MP4); with --video the strip is drawn only where --out is given",
    )
    add_video_speed(show)
    show.set_defaults(func=cmd_show, run_flags=run_flags, check_args=missing_out)


def missing_out(args: argparse.Namespace) -> str | None:
    """At parse (graspsim.cli.parse_args): where the strip goes, unless RUN_DIR or --video says it."""
    if args.run_dir is None and args.out is None and args.video is None:
        return (
            "the following arguments are required: --out (a PNG file or a folder), unless RUN_DIR or --video is given"
        )
    return None


def _show_request(args: argparse.Namespace) -> tuple[Any, Path | None]:
    """The run to show an attempt of: RUN_DIR's run.json, or the flags; and the journal's folder, if any."""
    from graspsim.protocol.journal import RunDirectory
    from graspsim.protocol.request import RunRequest

    if args.run_dir is None:
        return RunRequest(config_from_flags(args), policy_ref(args), args.index + 1, args.seed), None
    given = [a for a in args.run_flags if getattr(args, a.dest) != a.default]
    if given:
        flag = given[0].option_strings[0]
        raise SpecError(
            "command line",
            flag,
            getattr(args, given[0].dest),
            f"show {args.run_dir} takes the run's own config "
            "and policy from its run.json; drop the flag (or show without RUN_DIR)",
        )
    run_dir = RunDirectory(args.run_dir)
    request = RunRequest.from_identity(run_dir.read_identity(), str(run_dir.run_file))
    if args.index >= request.attempts:
        raise SpecError(
            "command line", "--index", args.index, f"{args.run_dir} holds attempts 0-{request.attempts - 1}"
        )
    return request, run_dir.path


def journal_note(record: dict[str, Any], run_dir: Path | None) -> str:
    """Whether the shown attempt ended as the run's journal says it did."""
    from graspsim.records import ATTEMPTS_FILE, read_journal

    if run_dir is None:
        return ""
    logged = read_journal(run_dir / ATTEMPTS_FILE).get(int(record["index"]))
    if logged is None:
        return " (not in the journal yet)"
    if logged["outcome"] == json.loads(json.dumps(record["outcome"])):  # category and every measurement
        return " (as in the journal)"
    return f" (the journal says {logged['outcome']['category']}: the run is not reproduced here)"


def attempt_frames(request: Any, policy: Any, index: int, video: Path | None, speed: float) -> tuple[Any, Any, Any]:
    """`show` and `replay`: the attempt run once, its record, strip frames and policy view; with `video`, filmed
    into that file as it runs (at `speed` simulated seconds per second)."""
    from graspsim.protocol.rig import Rig

    if video is None:
        from graspsim.studies.inspect import capture_attempt_frames

        return capture_attempt_frames(Rig(request.config), policy, request.seed, index)
    from graspsim.studies.video_capture import VideoSettings, film_attempt

    settings = VideoSettings(speed=speed)
    filmed = film_attempt(Rig(request.config), policy, request.seed, index, video, settings, request.policy.spec)
    return filmed.record, filmed.strip_frames, filmed.policy_view


def cmd_show(args: argparse.Namespace) -> int:
    from graspsim.report.strip import compose_strip

    video = video_path(args.video) if args.video is not None else None
    request, run_dir = _show_request(args)
    out = None  # with --video, the strip only where --out asks for it
    if video is None or args.out:
        out = writable_out(image_path(args.out or run_dir, f"attempt-{request.seed}-{args.index}.png"), "--out", False)
    policy = checked_policy(request.policy, request.config)
    record, frames, policy_view = attempt_frames(request, policy, args.index, video, args.video_speed)
    if out is not None:
        compose_strip(record, frames, policy_view, out, rules=request.config.scoring)
    category = record["outcome"]["category"]
    written = " and ".join(str(path) for path in (out, video) if path is not None)
    print(f"{written}: attempt {args.index} of seed {request.seed}: {category}{journal_note(record, run_dir)}")
    return 0
