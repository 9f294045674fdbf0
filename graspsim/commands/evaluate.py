"""`graspsim evaluate`: a policy's Cornell rectangle accuracy on a dataset's held-out scenes, image-wise and
object-wise, under each light level (graspsim.dataset.evaluate)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from graspsim.atomic import write_text
from graspsim.commands.common import EXIT_POLICY_FAILED, checked_policy, policy_failed_exit, writable_file
from graspsim.commands.flags import add_policy_args, light_levels_arg, policy_ref
from graspsim.errors import SpecError
from graspsim.progress import progress_bar

COMMANDS = (
    ("evaluate", "a policy's Cornell rectangle accuracy on a dataset's held-out split, image- and object-wise"),
)
SPLIT_CHOICES = ("image", "object", "both")
# what `graspsim` says on Ctrl-C (cli.main): evaluate resumes nothing, and writes only at the end
INTERRUPTED_HINT = "nothing was written (the results are written once every image is scored)"


def register(sub: Any) -> None:
    """The `evaluate` subcommand."""
    parser = sub.add_parser("evaluate", description=COMMANDS[0][1])
    add_policy_args(parser, None)
    parser.add_argument("--data", required=True, metavar="DIR", help="a dataset folder (graspsim dataset generate)")
    parser.add_argument(
        "--split",
        choices=SPLIT_CHOICES,
        default="both",
        help="image: held-out scenes; object: scenes of held-out objects; both: one table row each",
    )
    parser.add_argument(
        "--lights",
        type=light_levels_arg,
        default=None,
        help="comma-separated light levels to evaluate under (default: every level the dataset rendered)",
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON instead of a table")
    parser.add_argument("--out", default=None, metavar="FILE.json", help="also write the results (JSON) here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--allow-errors",
        action="store_true",
        help="exit 0 even when more than half the predictions failed (raised or returned no valid grasp); "
        f"else exit {EXIT_POLICY_FAILED} after the table",
    )
    parser.set_defaults(func=cmd_evaluate, interrupted_hint=INTERRUPTED_HINT)


def _failed_sentence(cells: list[Any]) -> str | None:
    failed, scenes = sum(c.failed for c in cells), sum(c.scenes for c in cells)
    if 2 * failed <= scenes:
        return None
    top = next((c.errors[0] for c in cells if c.errors), ("?", failed))
    return (
        f"{failed} of {scenes} predictions failed, most often {top[0]!r} ({top[1]} x): the policy, not its "
        "grasps, failed; --allow-errors accepts such an evaluation"
    )


def cmd_evaluate(args: argparse.Namespace) -> int:
    from graspsim.commands.dataset import open_data
    from graspsim.config import AttemptConfig
    from graspsim.dataset.evaluate import evaluate_policy, format_table, result_json, total_predictions

    dataset = open_data(args.data)
    for level in args.lights or ():
        if level not in dataset.lights:
            raise SpecError("command line", "--lights", level, f"{args.data} has {', '.join(dataset.lights)}")
    out = writable_file(args.out, "--out") if args.out else None
    splits = ("image", "object") if args.split == "both" else (args.split,)
    ref = policy_ref(args)
    policy = checked_policy(ref, AttemptConfig.from_dict(dataset.manifest["config"]))
    total = total_predictions(dataset, splits, args.lights)
    with progress_bar(total, args.quiet, "image") as bar:
        cells = evaluate_policy(dataset, policy, splits, args.lights, progress=lambda _: bar.update(1))
    result = result_json(
        cells,
        policy={"spec": ref.spec, "args": dict(ref.args)},
        data=str(args.data),
        dataset={"graspsim": dataset.manifest.get("graspsim"), "settings": dataset.manifest.get("settings")},
    )
    text = json.dumps(result, indent=1)
    if out is not None:
        write_text(out, text + "\n")  # whole or not at all (graspsim.atomic)
    print(text if args.json else format_table(cells))
    if out is not None and not args.json:
        print(f"\nwrote {out}")
    return policy_failed_exit(_failed_sentence(cells), args)
