"""`graspsim sweep`: several policies under several light levels and interference sets, every cell on the same
scenes (paired), one run directory per cell, resumable as a whole, one progress bar, one combined table
(graspsim.studies.sweep)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from graspsim.commands.backend_flags import add_backend_flags, chosen_backend, ray_settings
from graspsim.commands.common import (
    EXIT_POLICY_FAILED,
    default_text,
    policy_failed_exit,
    protocol_attempts,
    used_workers,
    writable_out,
)
from graspsim.commands.flags import (
    COMMAND_FLAGS,
    CONFIG_FLAGS,
    POLICY_ARG_HELP,
    POLICY_HELP,
    attempt_count_arg,
    config_from_flags,
    light_levels_arg,
    non_negative_int_arg,
    worker_count_arg,
)
from graspsim.config import AttemptConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef, check_policy_text, parse_policy_args
from graspsim.progress import progress_bar

COMMANDS = (("sweep", "policies x light levels x interference sets on the same scenes: a run per cell, one summary"),)
DEFAULT_ATTEMPTS = 200
ALL_LIGHTS = ("normal", "A", "B", "C", "D")
DESCRIPTION = """\
The cells are every policy x every light level x every interference set.  The interference sets are `none`
(always, first), then the protocol file's perturbation_sets, then each --perturb-set; a set adds its
interferences to the config's own, which every cell has (--perturb as in `graspsim run`, or the protocol's
[sensor] perturbations).  Every cell runs attempts 0..N-1 of the same seed, so attempt i is the same scene in
every cell and two cells compare attempt by attempt.  With --protocol, a config flag, --lights or --seed
typed here overrides the file's field (--attempts may grow a run and is no override).

OUT holds sweep.json (what the sweep is), one run directory per cell, POLICY/light-LEVEL[+NAME=VALUE...]
(`graspsim show OUT/ggcnn/light-A --index 3` shows one attempt of it), and sweep_summary.json (per cell:
attempts, successes, rate, Wilson 95 % interval, outcome counts).  The same command again resumes the sweep
(finished cells kept, a half-done one resumed from its journal) or, with more --attempts, grows every cell;
another sweep into the same OUT is refused, naming what differs.

Exit status: 0; 3 when, in any cell, more than half the attempts ended in policy_error or invalid_prediction
(the rule of `graspsim run`, cell by cell: such a cell measures the policy's failure, not its grasps), after
every cell has run and the table is printed, unless --allow-errors; 2 for a mistake, before any directory
exists."""


class _Unset:
    """A config flag's default, marked as not given: with --protocol only the flags typed override the file."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def __str__(self) -> str:
        return default_text(self.value)


def _plain(value: Any) -> Any:
    return value.value if isinstance(value, _Unset) else value


def _given(value: Any) -> bool:
    """Whether a config flag was typed: a marked default, an empty repeat list and an unset switch were not."""
    return not isinstance(value, _Unset) and value not in ([], False)


def _add_config_flags(parser: argparse.ArgumentParser) -> None:
    """`graspsim run`'s config flags but --light (the sweep's levels are --lights), defaults marked unset."""
    group = parser.add_argument_group("attempt config (the defaults are the config dataclasses' own)")
    for row in COMMAND_FLAGS["run"]:
        if "light" in row.fields:
            continue
        row.add_to(group)  # type: ignore[arg-type]  (an argument group adds arguments as a parser does)
        action = group._group_actions[-1]
        if row.kind in ("value", "count_range"):
            action.default = _Unset(action.default)


def register(sub: Any) -> None:
    """The `sweep` subcommand."""
    parser = sub.add_parser("sweep", description=COMMANDS[0][1] + "\n\n" + DESCRIPTION)
    _add_grid_flags(parser)
    _add_config_flags(parser)
    _add_run_flags(parser)
    parser.set_defaults(func=cmd_sweep)


def _add_grid_flags(parser: argparse.ArgumentParser) -> None:
    """What the cells are: the protocol, the policies (rows), the light levels (columns), the interference sets."""
    parser.add_argument(
        "--protocol",
        default=None,
        metavar="FILE",
        help="a protocol file (TOML): its config, light levels, interference sets, attempts and seed; every flag "
        "typed here overrides its field (default: none, the flags alone)",
    )
    parser.add_argument(
        "--policy",
        required=True,
        metavar="P1,P2,...",
        help=f"comma-separated policies, one table row each; {POLICY_HELP}",
    )
    parser.add_argument(
        "--policy-arg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"{POLICY_ARG_HELP}; given to every policy of the sweep, and part of each cell's folder name",
    )
    parser.add_argument(
        "--lights",
        type=light_levels_arg,
        default=None,
        help="comma-separated light levels, one column each (default: the protocol's lights, else its scene.light; "
        "without --protocol normal,A,B,C,D)",
    )
    parser.add_argument(
        "--perturb-set",
        action="append",
        default=[],
        metavar="NAME[=V],...",
        help="one more interference set (repeatable): interferences applied together, in order, e.g. "
        "gaussian_noise=0.02,salt_pepper; `none` is always the first set",
    )


def _add_run_flags(parser: argparse.ArgumentParser) -> None:
    """How every cell runs: attempts, seed, workers, where, and how it reports."""
    parser.add_argument(
        "--attempts",
        type=attempt_count_arg,
        default=None,
        metavar="N",
        help=f"attempts per cell, may grow on resume (default: the protocol's, else {DEFAULT_ATTEMPTS})",
    )
    parser.add_argument(
        "--seed",
        type=non_negative_int_arg,
        default=None,
        metavar="N",
        help="every cell's seed: attempt i draws from (seed, i) (default: the protocol's, else 0)",
    )
    parser.add_argument(
        "--workers",
        type=worker_count_arg,
        default=1,
        metavar="N",
        help="processes running attempts, kept for every cell",
    )
    parser.add_argument(
        "--out", required=True, metavar="DIR", help="the sweep directory: sweep.json, one folder per cell, the summary"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no table (the directory is printed)")
    parser.add_argument(
        "--allow-errors",
        action="store_true",
        help="exit 0 even when, in a cell, more than half the attempts end in policy_error or invalid_prediction "
        f"(else: the cells and their most frequent messages, exit {EXIT_POLICY_FAILED})",
    )
    add_backend_flags(parser)


def _policies(text: str, policy_args: list[str]) -> tuple[PolicyRef, ...]:
    """The --policy list, each with every --policy-arg (as `graspsim run` takes them)."""
    check_policy_text(text, "--policy")
    specs = list(dict.fromkeys(spec.strip() for spec in text.split(",") if spec.strip()))
    if not specs:
        raise SpecError("command line", "--policy", text, "expected one or more policies, P1,P2,...")
    pairs = parse_policy_args(policy_args)
    return tuple(PolicyRef(spec, pairs) for spec in specs)


# a protocol field a sweep flag overrides -> the flag, so a refused override names what the user typed
_FLAG_OF_FIELD: dict[str, str] = {
    **{f"{row.section}.{name}": row.flag for row in CONFIG_FLAGS for name in row.fields},
    "seed": "--seed",
    "lights": "--lights",
}


def _typed_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The protocol fields the typed flags set ("SECTION.FIELD", seed, lights): a flag left at its default
    leaves the file's field alone."""
    overrides: dict[str, Any] = {}
    for row in CONFIG_FLAGS:
        if hasattr(args, row.dest) and _given(getattr(args, row.dest)):
            values = row.values(getattr(args, row.dest))
            overrides.update({f"{row.section}.{name}": value for name, value in values.items()})
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.lights:
        overrides["lights"] = list(args.lights)
    return overrides


def _protocol(args: argparse.Namespace) -> Any:
    """The protocol file with the typed flags laid over it (graspsim.protocol.protocol_file), or None."""
    if not args.protocol:
        return None
    from graspsim.protocol.protocol_file import ProtocolFileError, load_protocol

    try:
        protocol = load_protocol(args.protocol)
    except ProtocolFileError as exc:  # the file itself: missing or unreadable
        raise SpecError("command line", "--protocol", args.protocol, exc.reason) from None
    overrides = _typed_overrides(args)
    try:
        return protocol.with_overrides(overrides, source="command line") if overrides else protocol
    except SpecError as exc:
        flag = _FLAG_OF_FIELD.get(exc.field) if exc.source == "command line" else None
        raise exc if flag is None else SpecError("command line", flag, exc.value, exc.reason) from None


def _config(args: argparse.Namespace) -> AttemptConfig:
    """The config the flags alone describe, checked (the object set included) before anything is written."""
    return config_from_flags(argparse.Namespace(**{key: _plain(value) for key, value in vars(args).items()}))


def _perturbation_sets(args: argparse.Namespace, protocol: Any) -> tuple[tuple[tuple[str, float], ...], ...]:
    """`none`, the protocol file's `perturbation_sets`, then each --perturb-set, each once, in that order."""
    from graspsim.studies.sweep import parse_perturbation_set

    sets: list[tuple[tuple[str, float], ...]] = [()]
    if protocol is not None:
        sets += list(protocol.given_perturbation_sets or ())
    sets += [parse_perturbation_set(text) for text in args.perturb_set]
    return tuple(dict.fromkeys(sets))


def sweep_request(args: argparse.Namespace) -> Any:
    """The SweepRequest the flags (and the protocol file) describe; every mistake is refused here."""
    from graspsim.studies.sweep import SweepRequest

    policies = _policies(args.policy, args.policy_arg)
    protocol = _protocol(args)
    sets = _perturbation_sets(args, protocol)
    if protocol is None:
        return SweepRequest(
            _config(args),
            policies,
            tuple(args.lights or ALL_LIGHTS),
            sets,
            args.attempts or DEFAULT_ATTEMPTS,
            0 if args.seed is None else args.seed,
        )
    from graspsim.protocol.request import check_protocol_text

    identity = protocol.identity()
    check_protocol_text(identity)  # run.json and summary.json of every cell record it whole
    return SweepRequest(
        protocol.base,
        policies,
        tuple(protocol.lights),
        sets,
        args.attempts or protocol_attempts(protocol),
        protocol.seed,
        protocol=identity,
    )


def _progress(args: argparse.Namespace, out: Path, total: int) -> tuple[Any, Any, list[Any]]:
    """on_start (prints the sweep directory, always, then opens the bar) and on_record (moves it, and names the
    cell and its success so far)."""
    bars: list[Any] = []
    tally: dict[str, list[int]] = {}

    def on_start(cells: list[Any]) -> None:
        print(f"sweep directory {out} ({len(cells)} cells)", file=sys.stderr, flush=True)
        bars.append(progress_bar(total, args.quiet, "attempt", mininterval=0.5))

    def on_record(cell: Any, rec: dict[str, Any]) -> None:
        done = tally.setdefault(cell.folder, [0, 0])
        done[0] += int(rec["outcome"]["success"])
        done[1] += 1
        bars[0].update(1)
        bars[0].set_postfix_str(f"{cell.folder} success {done[0]}/{done[1]}", refresh=False)

    return on_start, on_record, bars


def _failed_sentence(summary: dict[str, Any]) -> str | None:
    from graspsim.report.summary import POLICY_FAILURES
    from graspsim.studies.sweep import failed_cells

    failed = failed_cells(summary)
    if not failed:
        return None
    first = failed[0]
    top = (first["errors"] or [{"message": "?"}])[0]["message"]
    return (
        f"{len(failed)} of {len(summary['cells'])} cells failed in the policy: in {first['folder']} "
        f"{first['policy_failures']} of {first['attempts']} attempts ended in {' or '.join(POLICY_FAILURES)}, most "
        f"often {top!r}; --allow-errors accepts such a sweep"
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    from graspsim.studies.sweep import SWEEP_SUMMARY_FILE, format_sweep_table, run_sweep

    request = sweep_request(args)
    ray = ray_settings(args)  # a Ray flag without --backend ray, or Ray missing, refused before any folder exists
    out = writable_out(Path(args.out), "--out", folder=True)
    total = len(request.cells()) * request.attempts
    on_start, on_record, bars = _progress(args, out, total)
    try:
        workers = used_workers(args.workers, request.attempts)
        with chosen_backend(ray) as backend:
            summary = run_sweep(request, out, workers=workers, on_record=on_record, on_start=on_start, backend=backend)
    finally:
        for bar in bars:
            bar.close()
    if not args.quiet:
        print(format_sweep_table(summary))
        print(f"\nwrote {out / SWEEP_SUMMARY_FILE} and one run directory per cell")
    return policy_failed_exit(_failed_sentence(summary), args)
