"""`graspsim compare DIR_A DIR_B`: two runs on the same scenes compared attempt by attempt (the exact McNemar
test, the paired difference with Newcombe's interval, the attempts that flipped); `graspsim power`: how many
attempts a comparison needs to detect a difference (graspsim.report.stats says which formulas and why)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from graspsim.commands.flags import flag_type, fraction_arg
from graspsim.errors import SpecError

COMMANDS = (
    ("compare", "two runs on the same scenes, attempt by attempt: exact McNemar, the difference, what flipped"),
    ("power", "how many attempts a comparison needs to detect a difference in success rate"),
)
DEFAULT_ALPHA = 0.05
DEFAULT_POWER = 0.8

# a non-zero difference of rates, -1 < D < 1 (negative: a drop)
difference_arg = flag_type(
    float,
    lambda value: None if -1.0 < value < 1.0 and value != 0.0 else "must be between -1 and 1 and not 0",
    "a number between -1 and 1",
    echo_text=True,
)


def register(sub: Any) -> None:
    """The `compare` and `power` subcommands."""
    compare = sub.add_parser("compare", description=COMMANDS[0][1])
    compare.add_argument("dir_a", metavar="DIR_A", help="the first run directory (A, the reference)")
    compare.add_argument("dir_b", metavar="DIR_B", help="the second run directory (B), on the same scene seeds")
    compare.add_argument("--json", action="store_true", help="print the comparison as JSON instead of text")
    compare.set_defaults(func=cmd_compare)

    power = sub.add_parser("power", description=COMMANDS[1][1])
    power.add_argument("--rate", type=fraction_arg, required=True, metavar="P", help="the success rate now (0-1)")
    power.add_argument(
        "--delta",
        type=difference_arg,
        required=True,
        metavar="D",
        help="the difference to detect (-0.1: a 10-point drop)",
    )
    power.add_argument(
        "--paired", action="store_true", help="both runs on the same scenes (compare's McNemar test), not independent"
    )
    power.add_argument(
        "--discordant",
        type=fraction_arg,
        default=None,
        metavar="F",
        help="with --paired: the fraction of attempts on which the two policies disagree (default: as if their "
        "outcomes were independent, P(1-P-D) + (P+D)(1-P); the least possible is |D|)",
    )
    power.add_argument(
        "--alpha", type=fraction_arg, default=DEFAULT_ALPHA, help="the two-sided test's significance level"
    )
    power.add_argument(
        "--power", type=fraction_arg, default=DEFAULT_POWER, help="the chance of detecting the difference"
    )
    power.add_argument("--json", action="store_true", help="print the result as JSON instead of text")
    power.set_defaults(func=cmd_power)


def cmd_compare(args: argparse.Namespace) -> int:
    from graspsim.report.collect import is_run_dir, load_run
    from graspsim.report.paired import compare_runs, format_comparison

    runs = []
    for name, path in (("DIR_A", args.dir_a), ("DIR_B", args.dir_b)):
        if not is_run_dir(Path(path)):
            raise SpecError("command line", name, path, "is not a run directory (run.json + attempts.jsonl)")
        runs.append(load_run(path))
    result = compare_runs(*runs)
    print(json.dumps(result, indent=1) if args.json else format_comparison(result))
    return 0


def _check_power_args(args: argparse.Namespace) -> float | None:
    """The discordant fraction to use (None unpaired), once the combination of flags is possible."""
    from graspsim.report.stats import discordance_range, independent_discordance

    other = args.rate + args.delta
    if not 0.0 <= other <= 1.0:
        raise SpecError(
            "command line", "--delta", args.delta, f"--rate {args.rate:g} + D must lie in 0-1, got {other:g}"
        )
    if not args.paired:
        if args.discordant is not None:
            raise SpecError("command line", "--discordant", args.discordant, "applies to a --paired comparison only")
        return None
    low, high = discordance_range(args.rate, args.delta)
    discordant = independent_discordance(args.rate, args.delta) if args.discordant is None else args.discordant
    if not low - 1e-12 <= discordant <= high + 1e-12:
        raise SpecError(
            "command line",
            "--discordant",
            discordant,
            f"rates {args.rate:g} and {other:g} can disagree on {low:g}-{high:g} of the attempts only",
        )
    return discordant


def cmd_power(args: argparse.Namespace) -> int:
    from graspsim.report.stats import discordance_range, paired_attempts, unpaired_attempts

    discordant = _check_power_args(args)
    if discordant is None:
        size = unpaired_attempts(args.rate, args.delta, args.alpha, args.power)
    else:
        size = paired_attempts(args.rate, args.delta, discordant, args.alpha, args.power)
    result: dict[str, Any] = {
        "attempts_per_run": size.attempts,
        "formula_value": size.exact_value,
        "paired": args.paired,
        "method": size.method,
        "assumptions": list(size.assumptions),
    }
    if discordant is not None:
        least = paired_attempts(
            args.rate, args.delta, discordance_range(args.rate, args.delta)[0], args.alpha, args.power
        )
        result |= {
            "discordant": discordant,
            "discordant_default": args.discordant is None,
            "exact_test_power": size.achieved_power,
            "exact_test_attempts": size.exact_attempts,
            "attempts_if_every_flip_one_way": least.attempts,
        }
    print(json.dumps(result, indent=1) if args.json else _power_text(result, args))
    return 0


def _power_text(result: dict[str, Any], args: argparse.Namespace) -> str:
    runs = "each of the two runs, on the same scene seeds" if args.paired else "each of the two runs"
    lines = [
        f"{result['attempts_per_run']} attempts in {runs} (formula: {result['formula_value']:.1f}) to detect "
        f"{args.rate:g} -> {args.rate + args.delta:g} ({args.delta * 100:+g} points)",
        f"method: {result['method']}",
        "assuming: " + "; ".join(result["assumptions"]),
    ]
    if args.paired:
        where = "the default: outcomes independent given the rates" if result["discordant_default"] else "--discordant"
        lines.append(f"discordant fraction {result['discordant']:.3g} ({where}); policies that fail on the same")
        lines.append(
            f"  scenes disagree less and need fewer: {result['attempts_if_every_flip_one_way']} if every flip "
            "went one way (the least discordance possible, |D|)"
        )
        exact = result["exact_test_attempts"]
        lines.append(
            f"the exact McNemar test (graspsim compare) has power {result['exact_test_power']:.3f} at "
            f"{result['attempts_per_run']} attempts"
            + (f"; it reaches {args.power:g} at {exact}" if exact and exact != result["attempts_per_run"] else "")
        )
    else:
        unpaired = math.ceil(result["formula_value"])
        lines.append(f"in all {2 * unpaired} attempts; on paired scenes (--paired) usually far fewer")
    return "\n".join(lines)
