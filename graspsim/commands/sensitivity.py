"""`graspsim sensitivity`: the benchmark's calibration, the oracle's grasp spoiled along each axis, one run
directory per point, then the JSON and the plot (graspsim.studies.sensitivity)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from graspsim.commands.backend_flags import add_backend_flags, chosen_backend, ray_settings
from graspsim.commands.common import used_workers, writable_out
from graspsim.commands.flags import add_config_args, add_seed, attempt_count_arg, config_from_flags, worker_count_arg
from graspsim.progress import progress_bar

COMMANDS = (
    ("sensitivity", "the benchmark's calibration: success against a ground-truth grasp spoiled along each axis"),
)


def register(sub: Any) -> None:
    """The `sensitivity` subcommand."""
    sens = sub.add_parser("sensitivity", description=COMMANDS[0][1])
    add_config_args(sens, "sensitivity")
    sens.add_argument(
        "--attempts", type=attempt_count_arg, default=100, metavar="N", help="attempts per point (may grow on resume)"
    )
    add_seed(sens, index=False)
    sens.add_argument(
        "--points",
        action="append",
        default=[],
        metavar="AXIS=V1,V2,...",
        help="the errors to try on one axis (repeatable): rotation (degrees, default 0,10,20,30,45,60,90), "
        "shift (cm, default 0,0.5,1,1.5,2,3,4), opening (cm, < 0 too narrow, default -5,-4,-3,-2,-1,0,1,2,4)",
    )
    sens.add_argument(
        "--workers", type=worker_count_arg, default=1, metavar="N", help="processes running attempts (per point)"
    )
    sens.add_argument(
        "--out",
        required=True,
        help="folder: one run directory per point (OUT/AXIS/VALUE, resumed), sensitivity.json, sensitivity.png",
    )
    sens.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    add_backend_flags(sens)
    sens.set_defaults(func=cmd_sensitivity)


def cmd_sensitivity(args: argparse.Namespace) -> int:
    """The spoiled oracle along each axis, one run directory per point, then the JSON and the plot."""
    from graspsim.studies.sensitivity import (
        PLOT_FILE,
        REPORT_FILE,
        SensitivityRequest,
        format_report,
        parse_points,
        run_sensitivity,
        value_text,
    )

    config = config_from_flags(args)
    ray = ray_settings(args)  # a Ray flag without --backend ray, or Ray missing, refused before any folder exists
    points = parse_points(args.points)
    out = writable_out(Path(args.out), "--out", folder=True)
    request = SensitivityRequest(config, args.attempts, args.seed, points)
    total = args.attempts * sum(len(values) for values in points.values())
    with progress_bar(total, args.quiet, "attempt") as bar:

        def on_point(axis: str, value: float, summary: dict[str, Any]) -> None:
            bar.write(f"{axis} {value_text(value)}: {summary['successes']}/{summary['attempts']}", file=sys.stderr)

        workers = used_workers(args.workers, args.attempts)
        with chosen_backend(ray) as backend:
            report = run_sensitivity(
                request,
                out,
                workers,
                on_record=lambda _: bar.update(1),
                on_point=None if args.quiet else on_point,
                backend=backend,
            )
    if not args.quiet:
        print(format_report(report))
    print(f"wrote {out / REPORT_FILE} and {out / PLOT_FILE}")
    return 0
