"""`graspsim dataset generate` (physics-labelled training data) and `graspsim dataset agreement` (how often the
floating gripper's label is the arm's verdict)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from graspsim.commands.backend_flags import add_backend_flags, ray_settings
from graspsim.commands.common import HelpFormatter, writable_file, writable_out
from graspsim.commands.flags import (
    add_config_args,
    config_from_flags,
    count_arg,
    light_levels_arg,
    non_negative_int_arg,
    worker_count_arg,
)
from graspsim.errors import SpecError
from graspsim.progress import progress_bar

COMMANDS = (("dataset", "make physics-labelled training data (dataset generate), check its labels against the arm"),)
GENERATE_HELP = "scenes rendered under each light level, their grasps labelled by floating-gripper trials"
AGREEMENT_HELP = "re-execute labelled grasps on the full arm and count how often its verdict is the label"
# what `graspsim` says on Ctrl-C (cli.main): the comparison is written only once every grasp is re-executed
AGREEMENT_INTERRUPTED = "nothing was written (the result is written once every grasp is re-executed)"


def register(sub: Any) -> None:
    """The `dataset` subcommand and its actions, generate and agreement."""
    dataset = sub.add_parser("dataset", description=COMMANDS[0][1])
    actions = dataset.add_subparsers(
        dest="dataset_command", required=True, metavar="ACTION", help="generate (make a dataset) or agreement"
    )
    generate = actions.add_parser("generate", description=GENERATE_HELP, help=GENERATE_HELP)
    add_config_args(generate, "dataset")
    generate.add_argument("--scenes", type=count_arg, required=True, metavar="N", help="scenes to make")
    generate.add_argument(
        "--lights", type=light_levels_arg, default="normal", help="comma-separated light levels rendered per scene"
    )
    generate.add_argument("--candidates", type=count_arg, default=10, metavar="N", help="antipodal grasps per object")
    generate.add_argument(
        "--negatives", type=non_negative_int_arg, default=5, metavar="N", help="hard negatives per object"
    )
    generate.add_argument(
        "--test-fraction", type=float, default=0.2, metavar="F", help="share of objects and of scenes held out"
    )
    generate.add_argument(
        "--seed", type=non_negative_int_arg, default=0, metavar="N", help="scene i is attempt (seed, i)"
    )
    generate.add_argument("--workers", type=worker_count_arg, default=2, metavar="N", help="worker processes")
    generate.add_argument(
        "--out", required=True, help="the dataset folder (an existing one of the same settings resumes)"
    )
    generate.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_flags(generate, "scenes")
    generate.set_defaults(func=cmd_generate)
    agreement = actions.add_parser("agreement", description=AGREEMENT_HELP, help=AGREEMENT_HELP)
    agreement.add_argument("--data", required=True, help="the dataset folder")
    agreement.add_argument("--grasps", type=count_arg, default=500, metavar="N", help="grasps re-executed")
    agreement.add_argument("--workers", type=worker_count_arg, default=2, metavar="N", help="worker processes")
    agreement.add_argument("--seed", type=non_negative_int_arg, default=0, metavar="N", help="which grasps")
    agreement.add_argument("--out", help="write the result as JSON here")
    agreement.add_argument("--quiet", action="store_true", help="no progress bar")
    agreement.set_defaults(func=cmd_agreement, interrupted_hint=AGREEMENT_INTERRUPTED)
    for parser in (generate, agreement):
        parser.formatter_class = HelpFormatter
        parser.allow_abbrev = False
        parser.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help="show the full traceback (default: off)"
        )


def open_data(path: str | Path, flag: str = "--data") -> Any:
    """The dataset at `path` (graspsim.dataset.store.Dataset), or one sentence naming the flag and the folder
    with what is wrong in it (its manifest missing or broken)."""
    from graspsim.dataset.store import Dataset

    try:
        return Dataset.open(path)
    except SpecError as exc:
        if exc.field == flag:
            raise
        raise SpecError("command line", flag, str(path), f"is not a graspsim dataset: {exc}") from None


def cmd_agreement(args: argparse.Namespace) -> int:
    from graspsim.dataset.agreement import format_agreement, label_agreement
    from graspsim.dataset.store import Dataset, write_json

    open_data(args.data)  # the dataset first: the default --out lies in it
    if args.out is not None:
        writable_file(args.out, "--out")
    out = writable_out(Path(args.out) if args.out else Path(args.data) / "agreement.json", "--out", folder=False)
    Dataset.open(args.data)  # a bad folder fails before any worker starts
    with progress_bar(None, args.quiet, "grasp") as bar:

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        result = label_agreement(args.data, args.grasps, args.workers, args.seed, progress)
    write_json(out, result)
    if not args.quiet:
        print(format_agreement(result))
        print(f"\nwrote {out}")
    return 0


def _open_output(out: Path, request: Any) -> None:
    """The dataset folder, refused (naming --out) where it holds a dataset of other settings, before the bar."""
    from graspsim.dataset.generate import open_output
    from graspsim.dataset.store import MANIFEST

    try:
        open_output(out, request)
    except SpecError as exc:
        if exc.source != str(out / MANIFEST):
            raise
        raise SpecError("command line", "--out", str(out), f"holds another dataset: {exc.reason}") from None


def cmd_generate(args: argparse.Namespace) -> int:
    from graspsim.dataset.generate import GenerateRequest, generate

    config = config_from_flags(args)
    ray = ray_settings(args)  # a Ray flag without --backend ray, or Ray missing, refused before any folder exists
    out = writable_out(Path(args.out), "--out", folder=True)
    request = GenerateRequest(
        config,
        scenes=args.scenes,
        seed=args.seed,
        lights=tuple(args.lights),
        candidates=args.candidates,
        negatives=args.negatives,
        test_fraction=args.test_fraction,
        command=args.command_line,
    )
    _open_output(out, request)  # generate() opens it again, finding the same manifest
    with progress_bar(args.scenes, args.quiet, "scene") as bar:
        bar.update(0)

        def on_scene(summary: dict[str, Any]) -> None:
            bar.update(1)
            bar.set_postfix(grasps=summary["grasps"], positive=summary["positives"], refresh=False)

        report = generate(request, out, workers=args.workers, on_scene=on_scene, ray=ray)
        bar.update(report.skipped)
    if not args.quiet:
        rate = report.grasps / report.seconds if report.seconds else 0.0
        print(
            f"{report.written} scenes written ({report.skipped} already there), {report.grasps} grasps labelled"
            f" ({report.positives} lift), {report.seconds:.0f} s: {rate:.1f} labelled trials/s,"
            f" {60 * report.written / max(report.seconds, 1e-9):.1f} scenes/min; {out}"
        )
    return 0
