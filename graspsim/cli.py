"""The `graspsim` command: run a protocol, show or render attempts, time them, list objects and policies.

Every mistake ends in one sentence on stderr naming the flag and the value (exit 2); anything unexpected in
one line with its type (exit 1), the traceback only under --debug.  Each command takes only the config flags
that mean something for it (COMMAND_FLAGS), so argparse refuses the others.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Literal, NoReturn

import graspsim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from graspsim.config import (
    ATTEMPTS_WHY,
    MAX_ATTEMPTS,
    AttemptConfig,
    ExecutionConfig,
    SceneConfig,
    ScoringConfig,
    SensorConfig,
    field_choices,
    field_default,
    validate_scene,
)
from graspsim.errors import GraspsimError, SpecError, escape_controls, shown_path
from graspsim.policy import PolicyRef, check_policy_text, load_policy, parse_policy_args, policy_slug, slug
from graspsim.registry import PolicyEntry, registered_policies
from graspsim.scene.lights import LIGHT_LEVELS
from graspsim.sensors.observation import Observation
from graspsim.sensors.perturb import PERTURBATIONS, parse_perturbation

_SECTION_CLASSES: dict[str, type] = {
    "scene": SceneConfig,
    "sensor": SensorConfig,
    "execution": ExecutionConfig,
    "scoring": ScoringConfig,
}


def _whole_number(text: str, least: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be at least {least}, got {value}")
    return value


def _positive_int(text: str) -> int:
    return _whole_number(text, 1)


def _at_most(value: int, most: int, why: str) -> int:
    if value > most:
        raise argparse.ArgumentTypeError(f"must be at most {most:,} ({why}), got {value}")
    return value


def _attempt_count(text: str) -> int:
    """--attempts: 1 to MAX_ATTEMPTS, refused at parse, before a directory is claimed for a count it cannot hold."""
    return _at_most(_whole_number(text, 1), MAX_ATTEMPTS, ATTEMPTS_WHY)


def _attempt_index(text: str) -> int:
    """--index: an attempt of a run, so below MAX_ATTEMPTS."""
    return _at_most(_whole_number(text, 0), MAX_ATTEMPTS - 1, f"no run holds more than {MAX_ATTEMPTS:,} attempts")


WORKERS_PER_CORE = 4


def cpu_cores() -> int:
    """The cores this process may run on (its affinity, where the OS says), else the machine's."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity is not None else os.cpu_count() or 1


def max_workers() -> int:
    """At most WORKERS_PER_CORE processes per core: each holds its own scene and policy (hundreds of MB), and
    beyond a few per core they only wait for one."""
    return WORKERS_PER_CORE * cpu_cores()


def _worker_count(text: str) -> int:
    """--workers: 1 to max_workers(), refused at parse, before any process is spawned."""
    why = (
        f"{WORKERS_PER_CORE} per CPU core, {cpu_cores()} here: each worker is a process holding its own scene and "
        "policy, and more only wait for a core"
    )
    return _at_most(_whole_number(text, 1), max_workers(), why)


def used_workers(workers: int, attempts: int) -> int:
    """Never more workers than attempts to run: a spare worker would load a scene and a policy for nothing."""
    return max(1, min(workers, attempts))


def _non_negative_int(text: str) -> int:
    """Seeds and indices: SeedSequence takes no negative entropy."""
    return _whole_number(text, 0)


def _light_levels(text: str) -> list[str]:
    levels = [level.strip() for level in text.split(",") if level.strip()]
    unknown = [level for level in levels if level not in LIGHT_LEVELS]
    if unknown or not levels:
        raise argparse.ArgumentTypeError(
            f"unknown light level {(unknown or [text])[0]!r} in {text!r}; known: {', '.join(LIGHT_LEVELS)}"
        )
    return levels


def _count_range(text: str) -> tuple[int, int]:
    try:
        low, _, high = text.partition("-")
        values = (int(low), int(high or low))
    except ValueError:
        raise SpecError("command line", "--clutter-count", text, "expected N or N-M") from None
    if not 1 <= values[0] <= values[1]:
        raise SpecError("command line", "--clutter-count", text, "expected 1 <= N <= M")
    return values


FlagKind = Literal["value", "count_range", "repeat", "switch_off"]


@dataclass(frozen=True)
class ConfigFlag:
    """One command-line flag over a config field, so the default and the accepted names are the field's own.

    kind: `value` (one field, one value), `count_range` (N-M into two fields), `repeat` (a repeatable flag
    collected into a tuple), `switch_off` (a flag that turns a True field off).
    """

    section: str  # the AttemptConfig section: scene | sensor | execution | scoring
    fields: tuple[str, ...]
    flag: str
    help: str
    kind: FlagKind = "value"
    type: Callable[[str], Any] | None = None
    metavar: str | None = None

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")

    @property
    def config_class(self) -> type:
        return _SECTION_CLASSES[self.section]

    def add_to(self, parser: argparse.ArgumentParser) -> None:
        if self.kind == "switch_off":
            parser.add_argument(self.flag, action="store_true", help=self.help)
            return
        if self.kind == "repeat":
            parser.add_argument(self.flag, action="append", default=[], metavar=self.metavar, help=self.help)
            return
        defaults = [field_default(self.config_class, f) for f in self.fields]
        default = "-".join(str(d) for d in defaults) if self.kind == "count_range" else defaults[0]
        parser.add_argument(
            self.flag,
            default=default,
            type=self.type,
            choices=field_choices(self.config_class, self.fields[0]),
            metavar=self.metavar,
            help=self.help,
        )

    def _perturbation(self, text: str) -> tuple[str, float]:
        """NAME[=VALUE], refused with the text as typed."""
        try:
            return parse_perturbation(text, self.flag)
        except SpecError as exc:
            raise SpecError("command line", self.flag, text, exc.reason) from None

    def values(self, given: Any) -> dict[str, Any]:
        """The config fields this flag's parsed value sets."""
        if self.kind == "switch_off":
            return {self.fields[0]: not given}
        if self.kind == "repeat":
            return {self.fields[0]: tuple(self._perturbation(text) for text in given)}
        if self.kind == "count_range":
            return dict(zip(self.fields, _count_range(given), strict=True))
        return {self.fields[0]: given}


CONFIG_FLAGS: tuple[ConfigFlag, ...] = (
    ConfigFlag("scene", ("robot",), "--robot", "arm that carries the parallel gripper"),
    ConfigFlag("scene", ("objects",), "--objects", "object set: a name in scenes/ or a .toml path", metavar="SET"),
    ConfigFlag("scene", ("layout",), "--layout", "one object, or a settled pile of several"),
    ConfigFlag(
        "scene",
        ("clutter_count", "clutter_max"),
        "--clutter-count",
        "objects in a clutter pile: N or N-M (drawn per attempt)",
        kind="count_range",
        metavar="N[-M]",
    ),
    ConfigFlag(
        "scene", ("target_rule",), "--target", "clutter target: nearest_centre, topmost, class:FAMILY", metavar="RULE"
    ),
    ConfigFlag(
        "scene", ("schedule",), "--schedule", "which object each attempt is about: object i % n, or blocks of N"
    ),
    ConfigFlag(
        "scene",
        ("attempts_per_object",),
        "--attempts-per-object",
        "consecutive attempts per object under the blocks schedule",
        type=_positive_int,
        metavar="N",
    ),
    ConfigFlag("scene", ("light",), "--light", "normal, or flashlight-only A-D"),
    ConfigFlag(
        "scene", ("light_scale",), "--light-scale", "multiplies the level's light (sweeps)", type=float, metavar="X"
    ),
    ConfigFlag("sensor", ("camera",), "--camera", "RGB-D camera preset"),
    ConfigFlag("sensor", ("mount",), "--mount", "overhead or eye in hand; default: the camera's usual mount"),
    ConfigFlag(
        "sensor",
        ("perturbations",),
        "--perturb",
        f"image interference after the sensor model (repeatable): {', '.join(PERTURBATIONS)}",
        kind="repeat",
        metavar="NAME[=VALUE]",
    ),
    ConfigFlag(
        "sensor", ("sensor_model",), "--no-sensor-model", "ideal colour: no gain, noise or quantisation", "switch_off"
    ),
    ConfigFlag("sensor", ("depth_noise",), "--depth-noise", "the camera's depth noise, or ideal depth"),
    ConfigFlag(
        "execution",
        ("grip_force_n",),
        "--grip-force",
        "force each jaw presses the object with, N",
        type=float,
        metavar="N",
    ),
    ConfigFlag(
        "execution",
        ("close_speed_m_s",),
        "--close-speed",
        "how fast the opening shrinks while the jaws close (2F-85: 0.02-0.15), m/s",
        type=float,
        metavar="M_S",
    ),
    ConfigFlag("execution", ("mode",), "--mode", "closed-loop: re-predict from the wrist camera during the approach"),
    ConfigFlag(
        "execution",
        ("replan_hz",),
        "--rate",
        "closed loop: re-predictions per simulated second",
        type=float,
        metavar="HZ",
    ),
    ConfigFlag(
        "execution",
        ("latency_s",),
        "--latency",
        "closed loop: simulated seconds each prediction takes (default: its measured inference time)",
        type=float,
        metavar="S",
    ),
    ConfigFlag(
        "scene",
        ("push_m",),
        "--push",
        "slide the target this far during the approach (a hidden pusher), m",
        type=float,
        metavar="M",
    ),
    ConfigFlag(
        "scene",
        ("push_deg",),
        "--push-deg",
        "turn the target this much during the approach, degrees",
        type=float,
        metavar="DEG",
    ),
    ConfigFlag("scoring", ("lift_height_m",), "--lift-height", "success height, m", type=float, metavar="M"),
    ConfigFlag("scoring", ("hold_s",), "--hold", "success hold time, s", type=float, metavar="S"),
    ConfigFlag(
        "scoring",
        ("protective_stop_n",),
        "--protective-stop",
        "the robot's net contact force that halts the arm (a collision), N",
        type=float,
        metavar="N",
    ),
    ConfigFlag("scoring", ("shake",), "--shake", "shake +-5 cm along x at 2 Hz for 2 s after the lift; hold after it"),
    ConfigFlag(
        "execution",
        ("policy_timeout_s",),
        "--policy-timeout",
        "seconds a prediction may take (the check at load too): past it, a policy_error, or a refusal at load",
        type=float,
        metavar="S",
    ),
    ConfigFlag(
        "execution",
        ("worker_memory_mb",),
        "--worker-memory-mb",
        "cap each spawned worker's address space at MB (RLIMIT_AS) and run every attempt in spawned workers (one "
        "with --workers 1), so a policy that crashes or allocates without bound costs only its attempt; a torch "
        "network's worker needs 2100-2500, 3000 leaves a margin (default: no limit)",
        type=int,
        metavar="MB",
    ),
)

# (config class, field) -> the flag that sets it, so an error from a config names what the user typed
FLAG_OF: dict[tuple[str, str], str] = {
    (row.config_class.__name__, name): row.flag for row in CONFIG_FLAGS for name in row.fields
}


_MOTION_FIELDS = ("push_m", "push_deg")  # the target pushed during the approach: only an executed attempt has one
_POLICY_FIELDS = ("policy_timeout_s",)  # how a policy's predictions are timed: only a command that runs one has it
# which config flags each command takes: a flag that would mean nothing for a command is not added to it, so
# argparse refuses it in one line.  render draws a scene under each of --lights and runs no grasp.
COMMAND_FLAGS: dict[str, tuple[ConfigFlag, ...]] = {
    "run": CONFIG_FLAGS,
    # show re-runs one attempt in this process: no worker to bound
    "show": tuple(row for row in CONFIG_FLAGS if "worker_memory_mb" not in row.fields),
    "bench": CONFIG_FLAGS,
    # the scene and grasp of every point; the policy is always oracle-spoiled (graspsim's own: never hangs)
    "sensitivity": tuple(row for row in CONFIG_FLAGS if not set(_POLICY_FIELDS) & set(row.fields)),
    "render": tuple(
        row
        for row in CONFIG_FLAGS
        if row.section in ("scene", "sensor") and not {"light", "target_rule", *_MOTION_FIELDS} & set(row.fields)
    ),
    # a dataset renders every level of --lights and labels grasps by floating-gripper trials (no shake, no
    # approach to re-plan, nothing pushed)
    "dataset": tuple(
        row
        for row in CONFIG_FLAGS
        if not {
            "light",
            "light_scale",
            "shake",
            "mode",
            "replan_hz",
            "latency_s",
            "worker_memory_mb",
            *_MOTION_FIELDS,
            *_POLICY_FIELDS,
        }
        & set(row.fields)
    ),
}
# why a command refuses a flag it does not take, where the flag exists for another command
_REFUSED_HINTS: dict[tuple[str, str], str] = {
    ("render", "--light"): "it draws every level of --lights (for example --lights D)",
}


def _add_config_args(parser: argparse.ArgumentParser, command: str) -> None:
    group = parser.add_argument_group("attempt config (the defaults are the config dataclasses' own)")
    for row in COMMAND_FLAGS[command]:
        row.add_to(group)  # type: ignore[arg-type]  (an argument group adds arguments as a parser does)


POLICY_HELP = (
    "the policy: a registered name (graspsim policies lists them), module:factory, path/to/file.py:factory, "
    "or a map network file: TorchScript .pt or torch.export .pt2"
)


POLICY_ARG_HELP = (
    "keyword argument for the policy factory (repeatable); a value that reads as an int, a float or true/false is "
    "passed as one"
)


def _add_policy_args(p: argparse.ArgumentParser, default: str | None) -> None:
    p.add_argument("--policy", default=default, required=default is None, metavar="SPEC", help=POLICY_HELP)
    p.add_argument("--policy-arg", action="append", default=[], metavar="KEY=VALUE", help=POLICY_ARG_HELP)
    p.add_argument(
        "--oracle-mask",
        action="store_true",
        help="target-class policies (drgnet): use the renderer's segmentation instead of the segmentation net",
    )


def _as_flag_error(exc: SpecError) -> SpecError:
    """A config's SpecError restated with the flag in place of the field (others pass through unchanged)."""
    flag = FLAG_OF.get((exc.source, exc.field))
    return exc if flag is None else SpecError("command line", flag, exc.value, exc.reason)


def _config(args: argparse.Namespace) -> AttemptConfig:
    """The attempt config the flags describe: every field checked, then the object set loaded and checked
    against it, so bad input fails here, before any run directory, worker or scene exists.  A flag the
    command does not take leaves its field at the default."""
    given: dict[str, dict[str, Any]] = {section: {} for section in _SECTION_CLASSES}
    for row in CONFIG_FLAGS:
        if hasattr(args, row.dest):
            given[row.section].update(row.values(getattr(args, row.dest)))
    try:
        config = AttemptConfig(**{name: cls(**given[name]) for name, cls in _SECTION_CLASSES.items()})
        validate_scene(config)
    except SpecError as exc:
        raise _as_flag_error(exc) from None
    return config


def _policy_ref(args: argparse.Namespace) -> PolicyRef:
    check_policy_text(args.policy, "--policy")
    pairs = parse_policy_args(args.policy_arg)
    if args.oracle_mask:
        pairs = (*pairs, ("oracle_mask", True))
    return PolicyRef(args.policy, pairs)


_slug, _policy_slug = slug, policy_slug  # file names of runs, sheets and cells: graspsim.policy's


def default_out(request: Any) -> Path:
    """runs/POLICY-ROBOT-OBJECTS-LAYOUT-LIGHT[-INTERFERENCES][-CAMERA][-MOUNT][-sSEED]: two runs that differ
    in any of these never meet in one directory (other fields: give --out)."""
    scene, sensor = request.config.scene, request.config.sensor
    light = scene.light if scene.light_scale == 1.0 else f"{scene.light}x{scene.light_scale:g}"
    parts = [_policy_slug(request.policy), scene.robot, Path(scene.objects).stem, scene.layout, light]
    if sensor.perturbations:
        parts.append("+".join(f"{name}{value:g}" for name, value in sensor.perturbations))
    if sensor.camera != field_default(SensorConfig, "camera"):
        parts.append(sensor.camera)
    if sensor.mount is not None:
        parts.append(sensor.mount)
    if request.seed != 0:
        parts.append(f"s{request.seed}")
    return Path("runs") / "-".join(_slug(part) for part in parts)


def _progress(
    args: argparse.Namespace, out: Path
) -> tuple[Callable[[], None], Callable[[dict[str, Any]], None], list[Any]]:
    """on_start (prints the run directory, always, then opens the bar) and on_record (moves it)."""
    from tqdm import tqdm

    bars: list[Any] = []  # the bar appears once the run is accepted: a policy that cannot load draws none
    tally = {"n": 0, "ok": 0}

    def on_start() -> None:
        print(f"run directory {shown_path(out)}", file=sys.stderr, flush=True)
        bars.append(
            tqdm(
                total=args.attempts,
                disable=args.quiet,
                unit="attempt",
                dynamic_ncols=True,
                file=sys.stderr,
                mininterval=0.5,
            )
        )

    def on_record(rec: dict[str, Any]) -> None:
        tally["n"] += 1
        tally["ok"] += int(rec["outcome"]["success"])
        bars[0].update(1)
        bars[0].set_postfix_str(f"success {tally['ok']}/{tally['n']} ({100 * tally['ok'] / tally['n']:.1f} %)")

    return on_start, on_record, bars


EXIT_POLICY_FAILED = 3  # a run whose attempts mostly failed in the policy, without --allow-errors


def _policy_failed(summary: dict[str, Any]) -> str | None:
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


def _dotted_flag_error(exc: SpecError) -> SpecError:
    """A protocol override's SpecError ("scene.light", from the command line) restated with the flag typed."""
    if exc.source != "command line":
        return exc  # about the file's own fields: it names the file
    section, _, name = exc.field.partition(".")
    flag = "--seed" if exc.field == "seed" else None
    if section in _SECTION_CLASSES:
        flag = FLAG_OF.get((_SECTION_CLASSES[section].__name__, name))
    return exc if flag is None else SpecError("command line", flag, exc.value, exc.reason)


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
        raise _dotted_flag_error(exc) from None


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
        return RunRequest(_config(args), _policy_ref(args), args.attempts, args.seed)
    protocol = protocol_from_flags(args, typed)
    args.attempts = args.attempts if "attempts" in typed else protocol_attempts(protocol)
    args.seed = protocol.seed
    return protocol.request(_policy_ref(args), args.attempts)


def protocol_attempts(protocol: Any) -> int:
    """A protocol file's own count of attempts, within MAX_ATTEMPTS (refused naming the file's field)."""
    from graspsim.protocol.request import check_attempts

    check_attempts(protocol.attempts, protocol.source, "attempts")
    return int(protocol.attempts)


def cmd_run(args: argparse.Namespace) -> int:
    # every field, and the object set against the config, before the runner is even imported: bad input
    # fails in a second or two, and before any run directory exists
    request = run_request(args)

    from graspsim.protocol.runner import run_protocol
    from graspsim.report.summary import format_table

    default = default_out(request)
    if request.protocol_name != "adhoc":  # two protocols of the same config never meet in one directory
        default = default.with_name(f"{_slug(request.protocol_name)}-{default.name}")
    out = check_out(Path(args.out) if args.out is not None else default, "--out", folder=True)
    on_start, on_record, bars = _progress(args, out)
    workers = used_workers(args.workers, request.attempts)
    try:
        summary = run_protocol(request, out, workers=workers, on_record=on_record, on_start=on_start)
    finally:
        for bar in bars:
            bar.close()
    if not args.quiet:
        print(format_table(summary))
        print(f"\nwrote {shown_path(out / 'attempts.jsonl')} and {shown_path(out / 'summary.json')}")
    if args.video:  # after the summary: the chosen attempts run again, filmed
        _film_run(request, out, args)
    return policy_failed_exit(_policy_failed(summary), args)


def policy_failed_exit(failed: str | None, args: argparse.Namespace) -> int:
    """The exit code of a command whose results are written: EXIT_POLICY_FAILED, with the sentence, where the
    policy rather than its grasps failed (`failed`), unless --allow-errors; else 0."""
    if failed and not args.allow_errors:
        print(f"graspsim: error: {failed}", file=sys.stderr)
        return EXIT_POLICY_FAILED
    return 0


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
            print(f"video: {video.path}{_journal_note(video.filmed.record, out)}: {cost}")

    film_run(request, out, args.video, VideoSettings(speed=args.video_speed), on_video)


def video_path(text: str) -> Path:
    """`--video FILE.mp4`: refused, before any work, unless an .mp4 file that can be written."""
    if Path(text).suffix.lower() != ".mp4":
        raise SpecError("command line", "--video", text, "the video is written as MP4: give a path ending in .mp4")
    return check_out(Path(text), "--video", folder=False)


def check_out(path: Path, flag: str, folder: bool) -> Path:
    """Refuse, before any work, a place that cannot be written: a file where a folder must be, or under one."""
    if folder and path.exists() and not path.is_dir():
        raise SpecError("command line", flag, str(path), "is a file, and this writes a folder")
    for above in path.parents:
        if above.exists():
            if not above.is_dir():
                raise SpecError("command line", flag, str(path), f"{shown_path(above)} is a file, not a folder")
            break
    return path


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def image_path(out: str | Path, name: str) -> Path:
    """`out` itself where it names an image file; else a folder (as run and render take) holding `name`."""
    out = Path(out)
    return out if out.suffix.lower() in IMAGE_SUFFIXES else out / name


def _show_request(args: argparse.Namespace) -> tuple[Any, Path | None]:
    """The run to show an attempt of: RUN_DIR's run.json, or the flags; and the journal's folder, if any."""
    from graspsim.protocol.journal import RunDirectory
    from graspsim.protocol.request import RunRequest

    if args.run_dir is None:
        return RunRequest(_config(args), _policy_ref(args), args.index + 1, args.seed), None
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


def _journal_note(record: dict[str, Any], run_dir: Path | None) -> str:
    """Whether the shown attempt ended as the run's journal says it did."""
    from graspsim.protocol.journal import ATTEMPTS_FILE, read_journal

    if run_dir is None:
        return ""
    logged = read_journal(run_dir / ATTEMPTS_FILE).get(int(record["index"]))
    if logged is None:
        return " (not in the journal yet)"
    if logged["outcome"] == json.loads(json.dumps(record["outcome"])):  # category and every measurement
        return " (as in the journal)"
    return f" (the journal says {logged['outcome']['category']}: the run is not reproduced here)"


def _checked_policy(ref: PolicyRef, config: AttemptConfig) -> Any:
    """The policy, loaded and probed once (as `run` does), so a broken one fails before any scene is built."""
    from graspsim.policy_check import check_policy

    policy = load_policy(ref)
    check_policy(policy, config, ref.spec)
    return policy


def cmd_show(args: argparse.Namespace) -> int:
    from graspsim.protocol.rig import Rig
    from graspsim.report.strip import compose_strip
    from graspsim.studies.inspect import capture_attempt_frames

    video = video_path(args.video) if args.video is not None else None
    request, run_dir = _show_request(args)
    out = None  # with --video, the strip only where --out asks for it
    if video is None or args.out:
        out = check_out(image_path(args.out or run_dir, f"attempt-{request.seed}-{args.index}.png"), "--out", False)
    policy = _checked_policy(request.policy, request.config)
    if video is None:
        record, frames, policy_view = capture_attempt_frames(Rig(request.config), policy, request.seed, args.index)
    else:
        record, frames, policy_view = _film_one(request, policy, args.index, video, args.video_speed)
    if out is not None:
        compose_strip(record, frames, policy_view, out, rules=request.config.scoring)
    category = record["outcome"]["category"]
    written = " and ".join(str(path) for path in (out, video) if path is not None)
    print(f"{written}: attempt {args.index} of seed {request.seed}: {category}{_journal_note(record, run_dir)}")
    return 0


def _film_one(request: Any, policy: Any, index: int, video: Path, speed: float) -> tuple[Any, Any, Any]:
    """`show --video`: the attempt filmed; its record, strip frames and policy view, as capture_attempt_frames."""
    from graspsim.protocol.rig import Rig
    from graspsim.studies.video_capture import VideoSettings, film_attempt

    settings = VideoSettings(speed=speed)
    filmed = film_attempt(Rig(request.config), policy, request.seed, index, video, settings, request.policy.spec)
    return filmed.record, filmed.strip_frames, filmed.policy_view


def cmd_render(args: argparse.Namespace) -> int:
    from graspsim.protocol.rig import Rig
    from graspsim.sensors.camera import desk_scale_text
    from graspsim.studies.inspect import render_light_sheet

    config = _config(args)
    check_out(Path(args.out), "--out", folder=True)
    perturbations = config.sensor.perturbations
    config = dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, perturbations=()))
    stats = render_light_sheet(Rig(config), args.seed, args.index, args.lights, args.out, perturbations)
    print(desk_scale_text(config.sensor.camera, config.resolved_mount))
    print(f"{'level':<8}{'mean':>8}{'noise':>8}{'gain':>7}{'depth valid':>13}")
    for row in stats:
        print(
            f"{row['level']:<8}{row['mean_brightness']:>8.1f}{row['noise']:>8.2f}{row['gain']:>7.1f}"
            f"{100 * row['depth_valid']:>12.1f}%"
        )
    print(f"wrote {Path(args.out) / 'sheet.png'}, rgb_<level>.png and depth_<level>.npy")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """The performance numbers (graspsim.studies.bench): per-phase wall time, the physics floor, render
    times, worker start-up, memory and attempts per second; a table, or --json, and --out keeps the JSON."""
    from graspsim.studies.bench import BenchRequest, format_bench, parse_skip, run_bench

    config = _config(args)
    skip = parse_skip(args.skip)
    out = check_out(Path(args.out), "--out", folder=False) if args.out else None
    ref = _policy_ref(args)
    policy = _checked_policy(ref, config)  # before any scene or worker: a broken policy fails in a second
    request = BenchRequest(
        config,
        ref,
        args.attempts,
        args.seed,
        args.workers_max,
        args.render_repeats,
        skip,
        workers_attempts=args.workers_attempts,
    )
    result = run_bench(request, policy, log=lambda line: print(line, file=sys.stderr, flush=True))
    text = json.dumps(result, indent=1)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    print(text if args.json else format_bench(result))
    if out is not None and not args.json:
        print(f"\nwrote {out}")
    return 0


def cmd_sensitivity(args: argparse.Namespace) -> int:
    """The spoiled oracle along each axis, one run directory per point, then the JSON and the plot."""
    from tqdm import tqdm

    from graspsim.studies.sensitivity import (
        PLOT_FILE,
        REPORT_FILE,
        SensitivityRequest,
        format_report,
        parse_points,
        run_sensitivity,
        value_text,
    )

    config = _config(args)
    points = parse_points(args.points)
    out = check_out(Path(args.out), "--out", folder=True)
    request = SensitivityRequest(config, args.attempts, args.seed, points)
    total = args.attempts * sum(len(values) for values in points.values())
    with tqdm(total=total, disable=args.quiet, unit="attempt", dynamic_ncols=True, file=sys.stderr) as bar:

        def on_point(axis: str, value: float, summary: dict[str, Any]) -> None:
            bar.write(f"{axis} {value_text(value)}: {summary['successes']}/{summary['attempts']}", file=sys.stderr)

        workers = used_workers(args.workers, args.attempts)
        report = run_sensitivity(
            request, out, workers, on_record=lambda _: bar.update(1), on_point=None if args.quiet else on_point
        )
    if not args.quiet:
        print(format_report(report))
    print(f"wrote {out / REPORT_FILE} and {out / PLOT_FILE}")
    return 0


def _sheet_path(sheet: str, set_name: str, several: bool) -> Path:
    """--sheet FILE.png, or a folder; with every set listed, one file per set beside the name given."""
    path = image_path(sheet, f"objects-{_slug(Path(set_name).stem)}.png")
    if several and path.suffix.lower() in IMAGE_SUFFIXES and path == Path(sheet):
        path = path.with_name(f"{path.stem}-{_slug(Path(set_name).stem)}{path.suffix}")
    return path


def cmd_objects(args: argparse.Namespace) -> int:
    from graspsim.scene.objects import available_sets, load_object_set

    names = [args.set] if args.set else available_sets()
    if args.sheet:
        check_out(Path(args.sheet), "--sheet", folder=Path(args.sheet).suffix.lower() not in IMAGE_SUFFIXES)
    rows = []
    for name in names:
        try:
            objects = load_object_set(name)
        except SpecError as exc:
            if exc.source != "--objects":  # a set file's own mistake names the file
                raise
            raise SpecError("command line", "--set", exc.value, exc.reason) from None
        rows += [{"set": name, **o.describe()} for o in objects]
        if args.sheet:
            from graspsim.report.objects_sheet import compose_objects_sheet
            from graspsim.scene.thumbnails import render_object_thumbnails

            title = f"object set {name}: {len(objects)} objects"
            sheet = _sheet_path(args.sheet, name, several=len(names) > 1)
            compose_objects_sheet(objects, render_object_thumbnails(objects), sheet, title)
            print(f"wrote {sheet}", file=sys.stderr)
    if args.json:
        print(
            json.dumps(
                [{k: r[k] for k in ("id", "family", "size", "graspable", "set", "category", "mass_kg")} for r in rows],
                indent=2,
            )
        )
        return 0
    print(f"{'set':<12}{'id':<32}{'family':<14}{'size mm':<18}{'mass g':>8}  graspable")
    for r in rows:
        size = "x".join(f"{1000 * s:.0f}" for s in r["size"])
        print(
            f"{r['set']:<12}{r['id']:<32}{r['family']:<14}{size:<18}{1000 * r['mass_kg']:>8.0f}  "
            f"{'yes' if r['graspable'] else 'no'}"
        )
    return 0


def _policy_rows() -> list[dict[str, Any]]:
    """Every registered policy (graspsim's and any installed package's), parameters counted without weights."""
    rows = []
    for entry in registered_policies().values():
        parts = entry.parameter_parts()  # builds the networks (on the meta device): once per entry
        rows.append(
            {
                "name": entry.name,
                "inputs": entry.inputs,
                "parameters": sum(parts.values()),
                "parameter_parts": parts,
                "checkpoint": str(entry.checkpoint) if entry.checkpoint_present() else None,
                "needs_checkpoint": entry.needs_checkpoint,
                "paper": entry.paper.citation() if entry.paper else None,
                "architecture": entry.architecture,
                "adapter": entry.adapter,
                "arguments": dict(entry.arguments),
                "description": entry.description,
            }
        )
    return rows


def _bench_observation() -> Observation:
    """One rendered observation of the default scene that carries what every policy may need."""
    from graspsim.protocol.rig import NEEDS, Rig

    return Rig(AttemptConfig()).observe(0, 0, needs=NEEDS)  # every extra: one observation serves every policy


def _bench_policy(entry: PolicyEntry, trained: bool) -> Any:
    """The policy to time: the real one where it can load, else the network's pipeline on initial weights."""
    if trained or not entry.needs_checkpoint:
        return load_policy(PolicyRef(entry.name))
    policy = entry.untrained(seed=0)
    if getattr(policy, "segmenter", None) is None:
        return policy
    # an untrained segmenter finds no object of the class, so the pipeline after it cannot run on its mask:
    # time the segmenter's pass plus the rest of the pipeline on the renderer's mask
    rest = entry.untrained(seed=0, oracle_mask=True)

    def predict(o: Any, seg: Any = policy, rest: Any = rest) -> Any:
        seg.class_mask(o, o.meta["target_class"])
        return rest.predict(o)

    return SimpleNamespace(predict=predict)


def _bench_policies(rows: list[dict[str, Any]], repeats: int) -> None:
    """Median CPU milliseconds per predict() at batch 1 on one rendered observation.

    Networks without a checkpoint are timed on their architecture with its initial weights: the time does
    not depend on the weights.
    """
    import statistics
    import time

    import torch

    torch.set_num_threads(1)
    obs = _bench_observation()
    registry = registered_policies()
    for row in rows:
        policy = _bench_policy(registry[row["name"]], trained=row["checkpoint"] is not None)
        policy.predict(obs)  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            policy.predict(obs)
            times.append(1000.0 * (time.perf_counter() - t0))
        row["cpu_ms"] = round(statistics.median(times), 2)


def cmd_policies(args: argparse.Namespace) -> int:
    rows = _policy_rows()
    if args.bench:
        _bench_policies(rows, args.repeats)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    bench = " cpu ms (1 thread)" if args.bench else ""
    print(f"{'name':<17}{'inputs':<14}{'parameters':>11}  {'checkpoint':<11}{bench}  paper / description")
    for r in rows:
        ckpt = "yes" if r["checkpoint"] else ("MISSING" if r["needs_checkpoint"] else "-")
        ms = f"{r['cpu_ms']:>17.2f}" if args.bench else ""
        about = r["paper"] or r["description"]
        print(f"{r['name']:<17}{r['inputs']:<14}{r['parameters']:>11,}  {ckpt:<11}{ms}  {about}")
    return 0


class _OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad flag reported on one line (the flag, the value, where to look), not a usage dump."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {escape_controls(message)} (see {self.prog} --help)\n")


def _default_text(value: Any) -> str:
    if value is False or value is None or value == [] or value == ():
        return "off" if value is False else "none"
    return str(value)


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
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
        return f"{text} (default: {_default_text(action.default)})".replace("%", "%%")


# (command, one line on what it does): the top-level description and each command's own
COMMANDS: tuple[tuple[str, str], ...] = (
    ("run", "run a policy's grasp attempts; writes attempts.jsonl, summary.json and run.json, resumable"),
    ("show", "draw one attempt as side-camera frames: of a finished run (show RUN_DIR --index N) or from flags"),
    ("render", "draw one scene under several light levels: a contact sheet and the raw frames"),
    ("bench", "time scene building and every phase of an attempt, in one process"),
    ("objects", "list the objects of a set (or of every set); --sheet draws them"),
    ("policies", "list the registered policies, their papers and sizes; --bench times them"),
    ("sensitivity", "the benchmark's calibration: success against a ground-truth grasp spoiled along each axis"),
    ("dataset", "make physics-labelled training data (dataset generate), check its labels against the arm"),
    ("train", "train a built-in network on a dataset; checkpoints, resumable, a loss log and curve"),
    ("evaluate", "a policy's Cornell rectangle accuracy on a dataset's held-out split, image- and object-wise"),
    ("sweep", "policies x light levels x interference sets on the same scenes: a run per cell, one summary"),
    ("report", "tables, plots and one self-contained HTML page (with failed attempts) of the runs below folders"),
    ("compare", "two runs on the same scenes, attempt by attempt: exact McNemar, the difference, what flipped"),
    ("power", "how many attempts a comparison needs to detect a difference in success rate"),
    ("check", "CI: fail when a policy's physical success falls below a committed baseline's; or write one"),
    ("replay", "re-run one attempt of a baseline exactly and show it (strip, video), as the check's failures list"),
)
DESCRIPTION = "graspsim: a headless MuJoCo grasping benchmark.\n\ncommands:\n" + "\n".join(
    f"  {name:<12} {about}" for name, about in COMMANDS
)


def _add_seed(p: argparse.ArgumentParser, index: bool) -> None:
    p.add_argument(
        "--seed", type=_non_negative_int, default=0, metavar="N", help="protocol seed: attempt i draws from (seed, i)"
    )
    if index:
        p.add_argument(
            "--index", type=_attempt_index, default=0, metavar="I", help="which attempt of the seed (0 is the first)"
        )


def _defaults_set_aside(actions: Sequence[argparse.Action]) -> dict[str, Any]:
    """Take these flags' defaults out of the parsed arguments (the help still says them), so what a parse gives
    is what the user typed: a protocol file's fields give way to those flags alone.  Returns {dest: default},
    which run_request puts back for the flags not typed."""
    set_aside = {}
    for action in actions:
        set_aside[action.dest] = action.default
        if "default" not in (action.help or "").lower():
            action.help = f"{action.help} (default: {_default_text(action.default)})".replace("%", "%%")
        action.default = argparse.SUPPRESS
    return set_aside


def _add_run(sub: Any) -> None:
    run = sub.add_parser("run", description=COMMANDS[0][1])
    _add_policy_args(run, None)
    run.add_argument(
        "--protocol",
        default=None,
        metavar="FILE.toml",
        help="a protocol file, or the name of a shipped one (docs/protocols.md; the papers' experiments: "
        "bcmfn-ec66, lahnet-lowlight, hmisr-interference, drgnet-target-class, ggcnn-moving, ggcnn-static; the CI "
        "gate: ci-gate): its fields, with the config flags, --attempts and --seed typed here laid over them",
    )
    first_overridable = len(run._actions)
    _add_config_args(run, "run")
    run.add_argument(
        "--attempts",
        type=_attempt_count,
        default=200,
        metavar="N",
        help="attempts in the run (may grow on resume; with a protocol file, its own count unless given)",
    )
    _add_seed(run, index=False)
    overridable = run._actions[first_overridable:]  # their defaults set aside: a protocol's fields give way to them
    run.add_argument(
        "--workers",
        type=_worker_count,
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
        type=_non_negative_int,
        default=0,
        metavar="K",
        help="after the run, film K attempts chosen evenly over it, half of them failures where there are any, "
        "into RUN_DIR/videos/attempt-SEED-INDEX-CATEGORY.mp4 (a resumed run keeps the videos it has)",
    )
    _add_video_speed(run)
    run.set_defaults(func=cmd_run, flag_defaults=_defaults_set_aside(overridable))


def _add_video_speed(p: argparse.ArgumentParser) -> None:
    from graspsim.commands.train import _positive_float

    p.add_argument(
        "--video-speed",
        type=_positive_float,
        default=1.0,
        metavar="X",
        help="with --video: simulated seconds per second of video (0.25 is four times slower, a frame every 10 ms)",
    )


def _add_show(sub: Any) -> None:
    show = sub.add_parser("show", description=COMMANDS[1][1])
    show.add_argument(
        "run_dir",
        nargs="?",
        default=None,
        metavar="RUN_DIR",
        help="a run directory: its run.json gives the config, policy and seed (no other flags needed)",
    )
    before = len(show._actions)
    _add_policy_args(show, "oracle")
    _add_config_args(show, "show")
    show.add_argument(
        "--seed", type=_non_negative_int, default=0, metavar="N", help="protocol seed (with RUN_DIR: the run's)"
    )
    run_flags = show._actions[before:]  # what RUN_DIR's run.json decides: giving one of these with it is refused
    show.add_argument(
        "--index", type=_attempt_index, default=0, metavar="I", help="which attempt of the seed (0 is the first)"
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
    _add_video_speed(show)
    show.set_defaults(func=cmd_show, run_flags=run_flags)


def _add_render(sub: Any) -> None:
    render = sub.add_parser("render", description=COMMANDS[2][1])
    _add_config_args(render, "render")
    _add_seed(render, index=True)
    render.add_argument(
        "--lights", type=_light_levels, default="normal,A,B,C,D", help="comma-separated light levels, one column each"
    )
    render.add_argument("--out", required=True, help="directory for sheet.png and the raw frames")
    render.set_defaults(func=cmd_render)


def _add_bench(sub: Any) -> None:
    bench = sub.add_parser("bench", description=COMMANDS[3][1])
    _add_policy_args(bench, "oracle")
    _add_config_args(bench, "bench")
    bench.add_argument(
        "--attempts", type=_attempt_count, default=20, metavar="N", help="attempts timed (phases, floor, worker memory)"
    )
    _add_seed(bench, index=False)
    bench.add_argument(
        "--workers-max", type=_worker_count, default=2, metavar="N", help="attempts/s for 1, 2, 4, ... N workers"
    )
    bench.add_argument(
        "--workers-attempts",
        type=_attempt_count,
        default=100,
        metavar="N",
        help="attempts in each worker count's run (attempts/s over a whole run and its second half)",
    )
    bench.add_argument(
        "--render-repeats", type=_positive_int, default=10, metavar="N", help="timed renders per camera, size and stage"
    )
    bench.add_argument(
        "--skip", default=None, metavar="A,B", help="sections to leave out: phases, floor, render, workers, machine"
    )
    bench.add_argument("--json", action="store_true", help="print the results as JSON instead of tables")
    bench.add_argument("--out", default=None, metavar="FILE.json", help="also write the results (JSON) here")
    bench.set_defaults(func=cmd_bench)


def _add_listings(sub: Any) -> None:
    objs = sub.add_parser("objects", description=COMMANDS[4][1])
    objs.add_argument("--set", default=None, help="object set name or .toml path (default: every shipped set)")
    objs.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    objs.add_argument(
        "--sheet", default=None, metavar="PATH", help="write a contact sheet: FILE.png, or a folder for objects-SET.png"
    )
    objs.set_defaults(func=cmd_objects)

    pol = sub.add_parser("policies", description=COMMANDS[5][1])
    pol.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    pol.add_argument("--bench", action="store_true", help="also time each policy: median CPU ms per image")
    pol.add_argument("--repeats", type=_positive_int, default=20, help="timed predictions per policy with --bench")
    pol.set_defaults(func=cmd_policies)


def _add_sensitivity(sub: Any) -> None:
    sens = sub.add_parser("sensitivity", description=dict(COMMANDS)["sensitivity"])
    _add_config_args(sens, "sensitivity")
    sens.add_argument(
        "--attempts", type=_attempt_count, default=100, metavar="N", help="attempts per point (may grow on resume)"
    )
    _add_seed(sens, index=False)
    sens.add_argument(
        "--points",
        action="append",
        default=[],
        metavar="AXIS=V1,V2,...",
        help="the errors to try on one axis (repeatable): rotation (degrees, default 0,10,20,30,45,60,90), "
        "shift (cm, default 0,0.5,1,1.5,2,3,4), opening (cm, < 0 too narrow, default -5,-4,-3,-2,-1,0,1,2,4)",
    )
    sens.add_argument(
        "--workers", type=_worker_count, default=1, metavar="N", help="processes running attempts (per point)"
    )
    sens.add_argument(
        "--out",
        required=True,
        help="folder: one run directory per point (OUT/AXIS/VALUE, resumed), sensitivity.json, sensitivity.png",
    )
    sens.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    sens.set_defaults(func=cmd_sensitivity)


_DEBUG_HELP = "show the full traceback of an error instead of one line"


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="graspsim", description=DESCRIPTION, formatter_class=_HelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--version", action="version", version=f"graspsim {graspsim.__version__}")
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", help="one of the commands above")
    from graspsim.commands import dataset, evaluate, train  # they build on this module's helpers

    for add in (_add_run, _add_show, _add_render, _add_bench, _add_listings, _add_sensitivity):
        add(sub)
    for command in (dataset, train, evaluate):
        command.add(sub)
    from graspsim.commands import sweep as sweep_command  # graspsim sweep

    sweep_command.add(sub)
    from graspsim.commands import compare, report  # graspsim report, compare and power

    for command in (report, compare):
        command.add(sub)
    from graspsim.commands import check as check_command  # graspsim check and replay

    check_command.add(sub)
    for command in sub.choices.values():
        command.formatter_class = _HelpFormatter
        command.allow_abbrev = False  # an abbreviation could silently mean another flag (--light, --lights)
        command.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help=f"{_DEBUG_HELP} (default: off)"
        )
    return parser


def command_parser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """The subcommand's own parser (its errors and help name the command)."""
    return parser._subparsers._group_actions[0].choices[name]  # type: ignore[union-attr]


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse, refusing a flag a command does not take in the command's own words (and why, where known); a
    nested command ("dataset generate") is named whole, and its own parser reports."""
    args, extra = parser.parse_known_args(argv)
    words, own = [], parser
    while choosers := [a for a in own._actions if isinstance(a, argparse._SubParsersAction)]:
        words.append(getattr(args, choosers[0].dest))
        own = choosers[0].choices[words[-1]]
    command = " ".join(words)
    if extra:
        flag = next((token.split("=")[0] for token in extra if token.startswith("-")), None)
        hint = _REFUSED_HINTS.get((command, flag or "")) or _close_flag(own, flag)
        message = f"unrecognized arguments: {' '.join(extra)}"
        if flag:
            message = f"{command} takes no {flag} (given: {' '.join(extra)})" + (f"; {hint}" if hint else "")
        own.error(message)
    for action in own._actions:  # an empty path (an unset shell variable) would silently mean "." or the default
        if action.dest in PATH_DESTS and action.option_strings and getattr(args, action.dest, None) == "":
            own.error(f"{action.option_strings[0]} '': an empty path names no file or folder; give one")
    if args.command == "show" and args.run_dir is None and args.out is None and args.video is None:
        command_parser(parser, "show").error(
            "the following arguments are required: --out (a PNG file or a folder), unless RUN_DIR or --video is given"
        )
    return args


# the flags that name a file or folder: given as "", each is refused (Path("") is ".", the current folder)
PATH_DESTS = frozenset({"out", "video", "sheet", "baseline", "data", "protocol", "checkpoint", "set"})


def _close_flag(parser: argparse.ArgumentParser, flag: str | None) -> str | None:
    """"did you mean --attempts?" for a mistyped flag the command has one close to; None otherwise."""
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
