"""`graspsim check`: fail a build whose policy no longer grasps as its committed baseline says it did (exit 0
pass, 1 regression, 2 a usage mistake); `graspsim replay`: re-run one attempt of a baseline exactly and show it.

The decision and the baseline file are graspsim.studies.check's; docs/ci.md says how to choose the attempts,
the thresholds and what to do when the check fails.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from graspsim.commands.backend_flags import add_backend_flags, chosen_backend, ray_settings
from graspsim.commands.common import (
    checked_policy,
    image_path,
    protocol_attempts,
    run_progress,
    used_workers,
    video_path,
    writable_out,
)
from graspsim.commands.compare import DEFAULT_ALPHA
from graspsim.commands.flags import (
    POLICY_HELP,
    add_policy_args,
    add_video_speed,
    attempt_count_arg,
    fraction_arg,
    non_negative_int_arg,
    policy_ref,
    probability_arg,
    worker_count_arg,
)
from graspsim.commands.show import attempt_frames
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef, parse_policy_args

COMMANDS = (
    ("check", "CI: fail when a policy's physical success falls below a committed baseline's; or write one"),
    ("replay", "re-run one attempt of a baseline exactly and show it (strip, video), as the check's failures list"),
)
EXIT_PASS, EXIT_REGRESSION = 0, 1  # usage mistakes exit 2, as every command's (graspsim.cli.main)


def register(sub: Any) -> None:
    """The `check` and `replay` subcommands."""
    _add_check(sub)
    _add_replay(sub)


def _add_check(sub: Any) -> None:
    check = sub.add_parser("check", description=COMMANDS[0][1] + " (exit 0 pass, 1 regression, 2 usage)")
    check.add_argument(
        "--protocol", required=True, metavar="FILE.toml", help="the protocol file the baseline was made from"
    )
    add_policy_args(check, None)
    check.add_argument(
        "--baseline",
        required=True,
        metavar="FILE.json",
        help="the baseline to compare with (with --update-baseline: the file written)",
    )
    check.add_argument(
        "--min-rate", type=probability_arg, default=0.0, metavar="X", help="fail below this success rate (0-1)"
    )
    check.add_argument(
        "--alpha", type=fraction_arg, default=DEFAULT_ALPHA, help="fail when the one-sided test's p-value is below it"
    )
    check.add_argument(
        "--attempts",
        type=attempt_count_arg,
        default=None,
        metavar="N",
        help="attempts to run (default: the protocol's); a baseline holding these indices pairs them",
    )
    check.add_argument(
        "--out",
        default=None,
        help="keep the candidate's run directory here; a finished run of the same request there is reused "
        "(default: a temporary folder, removed)",
    )
    check.add_argument(
        "--workers",
        type=worker_count_arg,
        default=1,
        metavar="N",
        help="processes running attempts (outcomes do not depend on it)",
    )
    check.add_argument(
        "--policy-timeout",
        type=float,
        default=None,
        metavar="S",
        help="seconds a prediction may take, the check at load too (default: the protocol's [execution] "
        "policy_timeout_s); laid over the protocol, so a baseline made under another limit is not paired",
    )
    check.add_argument(
        "--update-baseline",
        action="store_true",
        help="run and write --baseline instead of checking (refused where it holds another protocol's baseline)",
    )
    check.add_argument("--json", action="store_true", help="print the verdict as JSON instead of text")
    check.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_flags(check)
    check.set_defaults(func=cmd_check)


def _add_replay(sub: Any) -> None:
    replay = sub.add_parser("replay", description=COMMANDS[1][1])
    replay.add_argument("baseline", metavar="BASELINE", help="a baseline file (graspsim check --update-baseline)")
    replay.add_argument(
        "--index", type=non_negative_int_arg, required=True, metavar="I", help="which attempt of the baseline"
    )
    replay.add_argument(
        "--policy", default=None, metavar="SPEC", help=POLICY_HELP + " (default: the baseline's own policy)"
    )
    replay.add_argument(
        "--policy-arg", action="append", default=[], metavar="KEY=VALUE", help="keyword argument for --policy's factory"
    )
    replay.add_argument("--out", default=None, help="PNG file, or a folder for replay-SEED-INDEX.png (default: .)")
    replay.add_argument(
        "--video",
        default=None,
        metavar="FILE.mp4",
        help="write the attempt's video here (MP4); with --video the strip is drawn only where --out is given",
    )
    add_video_speed(replay)
    replay.set_defaults(func=cmd_replay)


def _progress(args: argparse.Namespace, out: Path | None, attempts: int) -> tuple[Any, Any, list[Any]]:
    """The run's progress bar (graspsim.commands.common's), told the count the run will hold."""
    shown = argparse.Namespace(attempts=attempts, quiet=args.quiet or args.json)
    return run_progress(shown, out or Path("(a temporary folder)"))


def cmd_check(args: argparse.Namespace) -> int:
    from graspsim.studies import check

    ray = ray_settings(args)  # a Ray flag without --backend ray, or Ray missing, refused before any folder exists
    out = writable_out(Path(args.out), "--out", folder=True) if args.out else None
    baseline = Path(args.baseline)
    writable_out(baseline, "--baseline", folder=False)
    loaded = None if args.update_baseline else check.load_baseline(baseline, flag="--baseline")
    request = _request(args)
    on_start, on_record, bars = _progress(args, out, request.attempts)
    try:
        if args.update_baseline:
            check.refuse_other_protocol(baseline, dict(request.protocol), flag="--baseline")
        workers = used_workers(args.workers, request.attempts)
        with chosen_backend(ray) as backend:
            summary, records = check.run_candidate(request, out, workers, on_record, on_start, backend)
    finally:
        for bar in bars:
            bar.close()
    if args.update_baseline:
        data = check.baseline_json(request, summary, records, check.update_command(request, baseline))
        check.write_baseline(baseline, data)
        print(
            f"wrote {baseline}: {data['successes']}/{len(records)} attempts succeeded, protocol sha256 "
            f"{data['protocol']['sha256']}"
        )
        return EXIT_PASS
    result = check.decide(loaded, request, records, args.min_rate, args.alpha, here=summary.get("machine"))
    print(json.dumps(result.to_json(), indent=1) if args.json else result.explanation())
    return result.exit_code


def _request(args: argparse.Namespace) -> Any:
    """The candidate's run: the protocol file under the policy, every mistake named by its flag."""
    from graspsim.protocol.protocol_file import load_protocol

    protocol = load_protocol(args.protocol, flag="--protocol")
    if args.policy_timeout is not None:
        try:
            protocol = protocol.with_overrides({"execution.policy_timeout_s": args.policy_timeout}, "command line")
        except SpecError as exc:
            raise SpecError("command line", "--policy-timeout", exc.value, exc.reason) from None
    attempts = args.attempts or protocol_attempts(protocol)
    return protocol.request(policy_ref(args), attempts)


def _replay_request(args: argparse.Namespace) -> tuple[Any, Any]:
    """The baseline and the run of its attempt: the baseline's own policy, or --policy's."""
    from graspsim.studies.check import load_baseline

    if args.policy is None and args.policy_arg:
        raise SpecError("command line", "--policy-arg", args.policy_arg[0], "applies to a --policy given here only")
    baseline = load_baseline(args.baseline, flag="BASELINE")
    policy = None if args.policy is None else PolicyRef(args.policy, parse_policy_args(args.policy_arg))
    if args.index not in baseline.rows:
        held = sorted(baseline.rows)
        span = f"{held[0]}-{held[-1]}" if held else "none"
        raise SpecError("command line", "--index", args.index, f"{args.baseline} holds attempts {span}")
    return baseline, baseline.request(policy)


def _replay_note(row: dict[str, Any], record: dict[str, Any]) -> str:
    """Whether the replayed outcome is the baseline's: bit for bit, in category only, or not at all."""
    from graspsim.studies.check import outcome_sha256

    category = record["outcome"]["category"]
    if outcome_sha256(record["outcome"]) == row.get("outcome_sha256"):
        return "as in the baseline (the same outcome, every measurement)"
    if category == row["category"]:
        return f"the baseline's category ({category}), but its measurements differ"
    return f"the baseline says {row['category']}: the outcome differs"


def cmd_replay(args: argparse.Namespace) -> int:
    from graspsim.report.strip import compose_strip

    video = video_path(args.video) if args.video is not None else None
    baseline, request = _replay_request(args)
    out = None
    if video is None or args.out:
        name = f"replay-{request.seed}-{args.index}.png"
        out = writable_out(image_path(args.out or ".", name), "--out", folder=False)
    policy = checked_policy(request.policy, request.config)
    record, frames, view = attempt_frames(request, policy, args.index, video, args.video_speed)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        compose_strip(record, frames, view, out, rules=request.config.scoring)
    written = " and ".join(str(path) for path in (out, video) if path is not None)
    category = record["outcome"]["category"]
    note = _replay_note(baseline.rows[args.index], record)
    print(f"{written}: attempt {args.index} of seed {request.seed}, {request.policy.spec}: {category}; {note}")
    return EXIT_PASS


__all__ = ["COMMANDS", "EXIT_PASS", "EXIT_REGRESSION", "cmd_check", "cmd_replay", "register"]
