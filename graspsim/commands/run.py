"""`graspsim run`: a policy's grasp attempts under the flags, or under a protocol file with the typed flags laid
over it; writes attempts.jsonl, summary.json and run.json (graspsim.protocol.runner), resumable."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from graspsim.commands.backend_flags import add_backend_flags, chosen_backend, ray_settings
from graspsim.commands.common import (
    EXIT_POLICY_FAILED,
    policy_failed_exit,
    policy_failed_sentence,
    protocol_attempts,
    run_progress,
    used_workers,
    writable_out,
)
from graspsim.commands.flags import (
    CONFIG_FLAGS,
    add_config_args,
    add_policy_args,
    add_seed,
    add_video_speed,
    attempt_count_arg,
    config_from_flags,
    defaults_set_aside,
    dotted_flag_error,
    non_negative_int_arg,
    policy_ref,
    worker_count_arg,
)
from graspsim.commands.show import journal_note
from graspsim.config import SensorConfig, field_default
from graspsim.errors import SpecError, shown_path
from graspsim.policy import policy_slug, slug

COMMANDS = (("run", "run a policy's grasp attempts; writes attempts.jsonl, summary.json and run.json, resumable"),)


def register(sub: Any) -> None:
    """The `run` subcommand."""
    run = sub.add_parser("run", description=COMMANDS[0][1])
    add_policy_args(run, None)
    run.add_argument(
        "--protocol",
        default=None,
        metavar="FILE.toml",
        help="a protocol file, or the name of a shipped one (docs/protocols.md; the papers' experiments: "
        "bcmfn-ec66, lahnet-lowlight, hmisr-interference, drgnet-target-class, ggcnn-moving, ggcnn-static; the CI "
        "gate: ci-gate): its fields, with the config flags, --attempts and --seed typed here laid over them",
    )
    first_overridable = len(run._actions)
    add_config_args(run, "run")
    run.add_argument(
        "--attempts",
        type=attempt_count_arg,
        default=200,
        metavar="N",
        help="attempts in the run (may grow on resume; with a protocol file, its own count unless given)",
    )
    add_seed(run, index=False)
    overridable = run._actions[first_overridable:]  # their defaults set aside: a protocol's fields give way to them
    run.add_argument(
        "--workers",
        type=worker_count_arg,
        default=1,
        metavar="N",
        help="processes running attempts (outcomes do not depend on it)",
    )
    run.add_argument(
        "--out",
        default=None,
        help="run directory, resumed if it holds the same run (more --attempts extend it); default: "
        "runs/POLICY-ROBOT-OBJECTS-LAYOUT-LIGHT[-INTERFERENCES][-CAMERA][-MOUNT][-sSEED]",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar and no table (the run directory is printed)")
    run.add_argument(
        "--allow-errors",
        action="store_true",
        help="exit 0 even when more than half the attempts end in policy_error or invalid_prediction "
        f"(else: their most frequent messages, exit {EXIT_POLICY_FAILED})",
    )
    run.add_argument(
        "--video",
        type=non_negative_int_arg,
        default=0,
        metavar="K",
        help="after the run, film K attempts chosen evenly over it, half of them failures where there are any, "
        "into RUN_DIR/videos/attempt-SEED-INDEX-CATEGORY.mp4 (a resumed run keeps the videos it has)",
    )
    add_video_speed(run)
    add_backend_flags(run)
    run.set_defaults(func=cmd_run, flag_defaults=defaults_set_aside(overridable))


def default_out(request: Any) -> Path:
    """runs/POLICY-ROBOT-OBJECTS-LAYOUT-LIGHT[-INTERFERENCES][-CAMERA][-MOUNT][-sSEED]: two runs that differ
    in any of these never meet in one directory (other fields: give --out)."""
    scene, sensor = request.config.scene, request.config.sensor
    light = scene.light if scene.light_scale == 1.0 else f"{scene.light}x{scene.light_scale:g}"
    parts = [policy_slug(request.policy), scene.robot, Path(scene.objects).stem, scene.layout, light]
    if sensor.perturbations:
        parts.append("+".join(f"{name}{value:g}" for name, value in sensor.perturbations))
    if sensor.camera != field_default(SensorConfig, "camera"):
        parts.append(sensor.camera)
    if sensor.mount is not None:
        parts.append(sensor.mount)
    if request.seed != 0:
        parts.append(f"s{request.seed}")
    return Path("runs") / "-".join(slug(part) for part in parts)


def protocol_from_flags(args: argparse.Namespace, typed: set[str]) -> Any:
    """--protocol's file with the config flags the user typed (`typed`: their dests) and --seed laid over its
    fields; a flag left out keeps the file's value.  A mistake in the file names the file, one in a flag the flag."""
    from graspsim.protocol.protocol_file import load_protocol

    protocol = load_protocol(args.protocol, flag="--protocol")
    overrides: dict[str, Any] = {}
    for row in CONFIG_FLAGS:
        if row.dest in typed:
            overrides.update({f"{row.section}.{k}": v for k, v in row.values(getattr(args, row.dest)).items()})
    if "seed" in typed:
        overrides["seed"] = args.seed
    try:
        return protocol.with_overrides(overrides, source="command line")
    except SpecError as exc:
        raise dotted_flag_error(exc) from None


def run_request(args: argparse.Namespace) -> Any:
    """The run the flags ask for: the flags alone (each at its default unless typed, as always), or with
    --protocol the file's protocol under the typed flags; --attempts, where typed, says how many of its attempts.
    Every field and the object set are checked here, before any run directory exists."""
    from graspsim.protocol.request import RunRequest

    set_aside = getattr(args, "flag_defaults", {})  # run's parser leaves an untyped flag out of args
    typed = {dest for dest in set_aside if hasattr(args, dest)}
    for dest in set_aside.keys() - typed:
        setattr(args, dest, set_aside[dest])
    if getattr(args, "protocol", None) is None:
        return RunRequest(config_from_flags(args), policy_ref(args), args.attempts, args.seed)
    protocol = protocol_from_flags(args, typed)
    args.attempts = args.attempts if "attempts" in typed else protocol_attempts(protocol)
    args.seed = protocol.seed
    return protocol.request(policy_ref(args), args.attempts)


def cmd_run(args: argparse.Namespace) -> int:
    # every field, and the object set against the config, before the runner is even imported: bad input
    # fails in a second or two, and before any run directory exists
    request = run_request(args)
    ray = ray_settings(args)  # a Ray flag without --backend ray, or Ray missing, refused before any folder exists

    from graspsim.protocol.runner import run_protocol
    from graspsim.report.summary import format_table

    default = default_out(request)
    if request.protocol_name != "adhoc":  # two protocols of the same config never meet in one directory
        default = default.with_name(f"{slug(request.protocol_name)}-{default.name}")
    out = writable_out(Path(args.out) if args.out is not None else default, "--out", folder=True)
    on_start, on_record, bars = run_progress(args, out)
    workers = used_workers(args.workers, request.attempts)
    try:
        with chosen_backend(ray) as backend:
            summary = run_protocol(
                request, out, workers=workers, on_record=on_record, on_start=on_start, backend=backend
            )
    finally:
        for bar in bars:
            bar.close()
    if not args.quiet:
        print(format_table(summary))
        print(f"\nwrote {shown_path(out / 'attempts.jsonl')} and {shown_path(out / 'summary.json')}")
    if args.video:  # after the summary: the chosen attempts run again, filmed
        _film_run(request, out, args)
    return policy_failed_exit(policy_failed_sentence(summary), args)


def _film_run(request: Any, out: Path, args: argparse.Namespace) -> None:
    """`run --video K`: K of the run's attempts filmed into OUT/videos/, each name printed as it is written."""
    from graspsim.studies.video_capture import VideoSettings, film_run

    def on_video(video: Any) -> None:
        if args.quiet:
            return
        if video.filmed is None:
            print(f"video: {video.path} (kept)")
        else:
            stats = video.filmed.stats
            cost = f"{stats.frames} frames in {stats.timings['total_s']:.1f} s"
            print(f"video: {video.path}{journal_note(video.filmed.record, out)}: {cost}")

    film_run(request, out, args.video, VideoSettings(speed=args.video_speed), on_video)
