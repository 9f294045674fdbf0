"""The `graspsim` command: the entry point, which builds the parser from the command modules
(graspsim.commands.COMMAND_MODULES) and holds the one error policy.

Every mistake ends in one sentence on stderr naming the flag and the value (exit 2); anything unexpected in
one line with its type (exit 1), the traceback only under --debug.  Each command takes only the config flags
that mean something for it (graspsim.commands.flags.COMMAND_FLAGS), so argparse refuses the others.
"""

from __future__ import annotations

import argparse
import difflib
import shlex
import sys
from collections.abc import Sequence

import graspsim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from graspsim.commands import COMMAND_MODULES, COMMANDS
from graspsim.commands.common import DEBUG_HELP, HelpFormatter, OneLineParser
from graspsim.commands.flags import REFUSED_HINTS
from graspsim.errors import GraspsimError, escape_controls

DESCRIPTION = "graspsim: a headless MuJoCo grasping benchmark.\n\ncommands:\n" + "\n".join(
    f"  {name:<12} {about}" for name, about in COMMANDS
)


def build_parser() -> argparse.ArgumentParser:
    """`graspsim` and every command's parser, each refusing abbreviations and taking --debug."""
    parser = OneLineParser(prog="graspsim", description=DESCRIPTION, formatter_class=HelpFormatter, allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"graspsim {graspsim.__version__}")
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", help="one of the commands above")
    for module in COMMAND_MODULES:
        module.register(sub)
    for command in sub.choices.values():
        command.formatter_class = HelpFormatter
        command.allow_abbrev = False  # an abbreviation could silently mean another flag (--light, --lights)
        command.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help=f"{DEBUG_HELP} (default: off)"
        )
    return parser


# the flags that name a file or folder: given as "", each is refused (Path("") is ".", the current folder)
PATH_DESTS = frozenset({"out", "video", "sheet", "baseline", "data", "protocol", "checkpoint", "set"})


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse, refusing a flag a command does not take in the command's own words (and why, where known); a
    nested command ("dataset generate") is named whole, and its own parser reports.  A command's own check of
    its parsed flags (set_defaults(check_args=...): a sentence, or None) reports the same way."""
    args, extra = parser.parse_known_args(argv)
    words, own = [], parser
    while choosers := [a for a in own._actions if isinstance(a, argparse._SubParsersAction)]:
        words.append(getattr(args, choosers[0].dest))
        own = choosers[0].choices[words[-1]]
    command = " ".join(words)
    if extra:
        flag = next((token.split("=")[0] for token in extra if token.startswith("-")), None)
        hint = REFUSED_HINTS.get((command, flag or "")) or _close_flag(own, flag)
        message = f"unrecognized arguments: {' '.join(extra)}"
        if flag:
            message = f"{command} takes no {flag} (given: {' '.join(extra)})" + (f"; {hint}" if hint else "")
        own.error(message)
    for action in own._actions:  # an empty path (an unset shell variable) would silently mean "." or the default
        if action.dest in PATH_DESTS and action.option_strings and getattr(args, action.dest, None) == "":
            own.error(f"{action.option_strings[0]} '': an empty path names no file or folder; give one")
    check_args = getattr(args, "check_args", None)
    if check_args is not None and (message := check_args(args)):
        own.error(message)
    return args


def _close_flag(parser: argparse.ArgumentParser, flag: str | None) -> str | None:
    """ "did you mean --attempts?" for a mistyped flag the command has one close to; None otherwise."""
    if not flag or not flag.startswith("--"):
        return None
    known = [name for action in parser._actions for name in action.option_strings if name.startswith("--")]
    close = difflib.get_close_matches(flag, known, n=1, cutoff=0.75)
    return f"did you mean {close[0]}?" if close else None


def _one_line(exc: BaseException) -> str:
    """The message on one line (a TOML parser's or a policy's may span lines), its control characters escaped:
    a path or value it echoes cannot rewrite the terminal."""
    return escape_controls(" ".join(str(exc).split()))


def main(argv: Sequence[str] | None = None) -> int:
    """The command; argparse mistakes exit 2 (SystemExit), graspsim's errors return 2, anything else 1."""
    args = parse_args(build_parser(), argv)
    if getattr(args, "command_line", None) is None:  # what a dataset's manifest and a training run record
        args.command_line = shlex.join(["graspsim", *(sys.argv[1:] if argv is None else argv)])
    debug = bool(getattr(args, "debug", False))
    try:
        return int(args.func(args))
    except KeyboardInterrupt as exc:  # a command's own words on how to go on (its interrupted_hint), if it has them
        hint = getattr(args, "interrupted_hint", None) or "run the same command again to resume"
        saved = f" ({_one_line(exc)})" if str(exc) else ""  # what a command saved before it stopped
        print(escape_controls(f"graspsim: interrupted{saved}; {hint}"), file=sys.stderr)
        return 130
    except GraspsimError as exc:
        if debug:
            raise
        print(f"graspsim: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:
        if debug:
            raise
        print(
            f"graspsim: error: {type(exc).__name__}: {_one_line(exc)} (run with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
