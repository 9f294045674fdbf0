"""What every command shares apart from its flags (graspsim.commands.flags): the parser's one-line errors and help
with defaults, the progress bar, the refusal of a place that cannot be written, the worker limits, and the
exit-code policy for a run whose policy rather than its grasps failed.

Every command module imports these from here, so a command never reaches into another command (or into
graspsim.cli, the entry point, which imports every command).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from graspsim.config import AttemptConfig
from graspsim.errors import SpecError, escape_controls, shown_path
from graspsim.policy import PolicyRef, load_policy
from graspsim.progress import progress_bar

DEBUG_HELP = "show the full traceback of an error instead of one line"


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad flag reported on one line (the flag, the value, where to look), not a usage dump."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {escape_controls(message)} (see {self.prog} --help)\n")


def default_text(value: Any) -> str:
    """A default as the help says it: off, none, or the value."""
    if value is False or value is None or value == [] or value == ():
        return "off" if value is False else "none"
    return str(value)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every flag's help ends with its default, unless the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        skip = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
        if isinstance(action, skip) or not action.option_strings or action.default is argparse.SUPPRESS:
            return text
        if "default" in text.lower():
            return text
        if action.required:
            return f"{text} (required)"
        return f"{text} (default: {default_text(action.default)})".replace("%", "%%")


# --- progress --------------------------------------------------------------------------------------------


def run_progress(
    args: argparse.Namespace, out: Path
) -> tuple[Callable[[], None], Callable[[dict[str, Any]], None], list[Any]]:
    """A run's on_start (prints the run directory, always, then opens the bar over args.attempts) and on_record
    (moves it, with the success so far); the caller closes the bars."""
    bars: list[Any] = []  # the bar appears once the run is accepted: a policy that cannot load draws none
    tally = {"n": 0, "ok": 0}

    def on_start() -> None:
        print(f"run directory {shown_path(out)}", file=sys.stderr, flush=True)
        bars.append(progress_bar(args.attempts, args.quiet, "attempt", mininterval=0.5))

    def on_record(rec: dict[str, Any]) -> None:
        tally["n"] += 1
        tally["ok"] += int(rec["outcome"]["success"])
        bars[0].update(1)
        bars[0].set_postfix_str(f"success {tally['ok']}/{tally['n']} ({100 * tally['ok'] / tally['n']:.1f} %)")

    return on_start, on_record, bars


# --- where results go ------------------------------------------------------------------------------------


def writable_out(path: Path, flag: str, folder: bool) -> Path:
    """Refuse, before any work, a place that cannot be written: a file where a folder must be, or under one."""
    if folder and path.exists() and not path.is_dir():
        raise SpecError("command line", flag, str(path), "is a file, and this writes a folder")
    for above in path.parents:
        if above.exists():
            if not above.is_dir():
                raise SpecError("command line", flag, str(path), f"{shown_path(above)} is a file, not a folder")
            break
    return path


def writable_file(path: str | Path, flag: str) -> Path:
    """A file to write at the end of the work, refused before it: under a file, or a folder itself."""
    path = writable_out(Path(path), flag, folder=False)
    if path.is_dir():
        raise SpecError("command line", flag, str(path), "is a folder, and this writes a file")
    return path


def video_path(text: str) -> Path:
    """`--video FILE.mp4`: refused, before any work, unless an .mp4 file that can be written."""
    if Path(text).suffix.lower() != ".mp4":
        raise SpecError("command line", "--video", text, "the video is written as MP4: give a path ending in .mp4")
    return writable_out(Path(text), "--video", folder=False)


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def image_path(out: str | Path, name: str) -> Path:
    """`out` itself where it names an image file; else a folder (as run and render take) holding `name`."""
    out = Path(out)
    return out if out.suffix.lower() in IMAGE_SUFFIXES else out / name


# --- workers ---------------------------------------------------------------------------------------------

WORKERS_PER_CORE = 4


def cpu_cores() -> int:
    """The cores this process may run on (its affinity, where the OS says), else the machine's."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity is not None else os.cpu_count() or 1


def max_workers() -> int:
    """At most WORKERS_PER_CORE processes per core: each holds its own scene and policy (hundreds of MB), and
    beyond a few per core they only wait for one."""
    return WORKERS_PER_CORE * cpu_cores()


def used_workers(workers: int, attempts: int) -> int:
    """Never more workers than attempts to run: a spare worker would load a scene and a policy for nothing."""
    return max(1, min(workers, attempts))


# --- policies and protocols ------------------------------------------------------------------------------


def checked_policy(ref: PolicyRef, config: AttemptConfig) -> Any:
    """The policy, loaded and probed once (as `run` does), so a broken one fails before any scene is built."""
    from graspsim.policy_check import check_policy

    policy = load_policy(ref)
    check_policy(policy, config, ref.spec)
    return policy


def protocol_attempts(protocol: Any) -> int:
    """A protocol file's own count of attempts, within MAX_ATTEMPTS (refused naming the file's field)."""
    from graspsim.protocol.request import check_attempts

    check_attempts(protocol.attempts, protocol.source, "attempts")
    return int(protocol.attempts)


# --- exit codes ------------------------------------------------------------------------------------------
# graspsim.cli.main: 0 done, 1 something unexpected, 2 a mistake (one sentence), 130 interrupted; a command
# whose results are written exits EXIT_POLICY_FAILED where its policy, not its grasps, failed.

EXIT_POLICY_FAILED = 3  # a run whose attempts mostly failed in the policy, without --allow-errors


def policy_failed_sentence(summary: dict[str, Any]) -> str | None:
    """The sentence for a run where more than half the attempts ended in policy_error or invalid_prediction."""
    from graspsim.report.summary import POLICY_FAILURES, policy_failures

    failed, n = policy_failures(summary), summary["attempts"]
    if 2 * failed <= n:
        return None
    top = (summary.get("errors") or [{"message": "?", "count": failed}])[0]
    return (
        f"{failed} of {n} attempts ended in {' or '.join(POLICY_FAILURES)}, most often {top['message']!r} "
        f"({top['count']} x): the policy, not the grasps, failed; --allow-errors accepts such a run"
    )


def policy_failed_exit(failed: str | None, args: argparse.Namespace) -> int:
    """The exit code of a command whose results are written: EXIT_POLICY_FAILED, with the sentence, where the
    policy rather than its grasps failed (`failed`), unless --allow-errors; else 0."""
    if failed and not args.allow_errors:
        print(f"graspsim: error: {failed}", file=sys.stderr)
        return EXIT_POLICY_FAILED
    return 0
