"""`graspsim train`: train a registered network on a graspsim dataset, as its recipe says (graspsim.training)."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graspsim.errors import SpecError

ABOUT = "train a built-in network on a dataset; checkpoints, resumable, a loss log and curve"
# what `graspsim` says on Ctrl-C (cli.main): the trainer saves after the current step, and only --resume goes on
INTERRUPTED_HINT = "add --resume to the same command to go on from its last save (RUN_DIR/last.pt)"


def _number(text: str, least: float, above: bool) -> float:
    """A finite number from `least` on (past it, where `above`): no nan or inf reaches a random draw."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    if value < least or (above and value == least):
        raise argparse.ArgumentTypeError(f"must be {'above' if above else 'at least'} {least:g}, got {text}")
    return value


def _positive_float(text: str) -> float:
    return _number(text, 0.0, above=True)


def _non_negative_float(text: str) -> float:
    return _number(text, 0.0, above=False)


def _focus_fraction(text: str) -> float:
    value = _probability(text)
    if value < 0.1:
        raise argparse.ArgumentTypeError(f"{text!r}: a window under a tenth of the input holds no object")
    return value


def _probability(text: str) -> float:
    value = _non_negative_float(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"a probability lies in [0, 1], got {text}")
    return value


def _rotation_deg(text: str) -> float:
    value = _non_negative_float(text)
    if value > 180:
        raise argparse.ArgumentTypeError(f"at most 180 (180 is the full circle already), got {text}")
    return value


def _zoom_range(text: str) -> tuple[float, float]:
    low, _, high = text.partition("-")
    try:
        values = (float(low), float(high or low))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW-HIGH such as 0.9-1.1, got {text!r}") from None
    if not all(math.isfinite(v) for v in values) or not 0 < values[0] <= values[1]:
        raise argparse.ArgumentTypeError(f"expected finite 0 < LOW <= HIGH, got {text!r}")
    return values


def _add_data_args(p: argparse.ArgumentParser) -> None:
    from graspsim.cli import _light_levels, _non_negative_int, _positive_int

    p.add_argument("--policy", required=True, metavar="NAME", help="a registered network (graspsim policies)")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset of `graspsim dataset generate`")
    p.add_argument("--epochs", required=True, type=_positive_int, metavar="E", help="passes over the training scenes")
    p.add_argument(
        "--lights",
        type=_light_levels,
        default="normal",
        metavar="L1,L2",
        help="stored light levels to train on: each epoch draws one per scene, uniformly",
    )
    p.add_argument(
        "--split",
        choices=("image", "object", "both"),
        default="image",
        help="which split's train part to use (both: scenes in both train parts, so neither test part is seen)",
    )
    p.add_argument("--limit-scenes", type=_positive_int, default=None, metavar="N", help="the first N training scenes")
    p.add_argument(
        "--val-scenes", type=_non_negative_int, default=16, metavar="N", help="test scenes for the validation loss"
    )
    p.add_argument("--seed", type=_non_negative_int, default=0, help="weights, scene order and augmentation")
    p.add_argument("--batch-size", type=_positive_int, default=None, metavar="B", help="default: the recipe's")


def _add_augmentation_args(p: argparse.ArgumentParser) -> None:
    from graspsim.sensors.perturb import PERTURBATIONS

    p.add_argument(
        "--perturb",
        action="append",
        default=[],
        metavar="NAME[=VALUE]",
        help=f"interference as `graspsim run --perturb` (repeatable): {', '.join(PERTURBATIONS)}",
    )
    p.add_argument(
        "--perturb-probability",
        type=_probability,
        default=0.5,
        metavar="P",
        help="each interference applies to a training sample with this probability",
    )
    p.add_argument(
        "--rotation-deg",
        type=_rotation_deg,
        default=180.0,
        metavar="DEG",
        help="rotation about the crop centre, uniform in [-DEG, DEG] (180: the full circle)",
    )
    p.add_argument("--zoom", type=_zoom_range, default="0.9-1.1", metavar="LOW-HIGH", help="zoom, uniform")
    p.add_argument(
        "--shift-px", type=_non_negative_float, default=8.0, metavar="PX", help="shift, uniform in [-PX, PX] px"
    )
    p.add_argument("--no-augment", action="store_true", help="no rotation, zoom, shift or interference")
    p.add_argument(
        "--focus",
        type=_focus_fraction,
        default=0.5,
        metavar="F",
        help="train on windows of this share of the input side around the object (1: the whole crop; validation"
        " always sees the whole crop)",
    )


def add(sub: Any) -> None:
    """The `train` subcommand."""
    from graspsim.cli import _positive_int

    p = sub.add_parser("train", description=ABOUT)
    _add_data_args(p)
    _add_augmentation_args(p)
    p.add_argument("--out", default=None, metavar="RUN_DIR", help="run folder; default: runs/train/POLICY")
    p.add_argument("--resume", action="store_true", help="go on from RUN_DIR/last.pt (same policy and dataset)")
    p.add_argument("--save-every-s", type=_positive_float, default=180.0, metavar="S", help="seconds between saves")
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="PATH",
        help="also write the shippable checkpoint here (graspsim/assets/weights/)",
    )
    p.add_argument("--threads", type=_positive_int, default=None, metavar="T", help="torch threads; default: all cores")
    p.add_argument("--device", default="cpu", help="torch device: cpu, or cuda where there is one")
    p.add_argument(
        "--half", action="store_true", help="ship float16 weights (default: only where float32 would pass 10 MB)"
    )
    p.add_argument("--cache-gb", type=_positive_float, default=4.0, metavar="GB", help="memory for decoded scenes")
    p.add_argument(
        "--max-steps", type=_positive_int, default=None, metavar="N", help="stop (saved, resumable) after N steps"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train, interrupted_hint=INTERRUPTED_HINT)


def settings_from(args: argparse.Namespace, command: str) -> Any:
    """The TrainSettings of parsed arguments, the interferences checked as `graspsim run` checks them."""
    from graspsim.sensors.perturb import parse_perturbation
    from graspsim.training.samples import NO_AUGMENTATION, Augmentation
    from graspsim.training.trainer import TrainSettings

    perturb = []
    for text in args.perturb:
        try:
            perturb.append(parse_perturbation(text, "--perturb"))
        except SpecError as exc:
            raise SpecError("command line", "--perturb", text, exc.reason) from None
    augmentation = (
        NO_AUGMENTATION
        if args.no_augment
        else Augmentation(args.rotation_deg, tuple(args.zoom), args.shift_px, tuple(perturb), args.perturb_probability)
    )
    return TrainSettings(
        policy=args.policy,
        data=Path(args.data),
        epochs=args.epochs,
        out=Path(args.out) if args.out else Path("runs") / "train" / args.policy,
        lights=tuple(args.lights),
        augmentation=augmentation,
        resume=args.resume,
        batch_size=args.batch_size,
        limit_scenes=args.limit_scenes,
        split=args.split,
        seed=args.seed,
        threads=args.threads,
        save_every_s=args.save_every_s,
        checkpoint=Path(args.checkpoint) if args.checkpoint else None,
        val_scenes=args.val_scenes,
        half=True if args.half else None,
        cache_gb=args.cache_gb,
        device=args.device,
        command=command,
        progress=not args.quiet,
        stop_after_steps=args.max_steps,
        focus=args.focus,
    )


def _check_policy(name: str) -> None:
    from graspsim.registry import registered_policies

    registry = registered_policies()
    trainable = ", ".join(n for n, entry in registry.items() if entry.training_factory is not None)
    if name not in registry:
        raise SpecError("command line", "--policy", name, f"is not a registered network; train trains {trainable}")
    if registry[name].training_factory is None:
        raise SpecError("command line", "--policy", name, f"has no network to train; train trains {trainable}")


def _check_device(text: str) -> None:
    import torch

    try:
        device = torch.device(text)
    except RuntimeError:
        raise SpecError("command line", "--device", text, "is not a torch device: cpu, cuda, cuda:N or mps") from None
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if (device.index or 0) >= count:
            raise SpecError("command line", "--device", text, f"this machine has {count} CUDA devices for torch")
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise SpecError("command line", "--device", text, "torch has no MPS device on this machine")
    elif device.type not in ("cpu", "cuda", "mps"):
        raise SpecError("command line", "--device", text, "graspsim trains on cpu, cuda or mps")


def _check_out(settings: Any) -> None:
    """A run folder that can be written; --resume only where a save is (the recipe's stages have their own)."""
    from graspsim import cli
    from graspsim.commands.dataset import file_out

    out = cli.check_out(Path(settings.out), "--out", folder=True)
    saves = [out / "last.pt", *sorted(out.glob("stage*/last.pt"))]
    if settings.resume and not any(save.is_file() for save in saves):
        raise SpecError("command line", "--resume", str(out / "last.pt"), "does not exist: there is nothing to resume")
    if not settings.resume and any(save.exists() for save in saves):
        raise SpecError(
            "command line", "--out", str(out), "holds a run (last.pt): add --resume or choose another --out"
        )
    if settings.checkpoint is not None:
        file_out(settings.checkpoint, "--checkpoint")


def check_settings(settings: Any) -> None:
    """Refuse, before any network is built or any file written, what the trainer would find only later."""
    from graspsim.commands.dataset import open_data

    _check_policy(settings.policy)
    dataset = open_data(settings.data)
    for level in settings.lights:
        if level not in dataset.lights:
            raise SpecError("command line", "--lights", level, f"{settings.data} has {', '.join(dataset.lights)}")
    if not dataset.split(settings.split, "train"):
        raise SpecError("command line", "--split", settings.split, f"{settings.data} has no training scene in it")
    _check_device(settings.device)
    _check_out(settings)


def cmd_train(args: argparse.Namespace) -> int:
    from graspsim.training.trainer import train

    command = getattr(args, "command_line", None) or shlex.join(["graspsim", *sys.argv[1:]])
    settings = settings_from(args, command)
    check_settings(settings)
    summary = train(settings)  # Ctrl-C: saved after the step; cli.main says how to go on (INTERRUPTED_HINT)
    losses = summary["training"]
    print(f"run folder:      {settings.out}")
    if summary.get("checkpoint"):
        print(f"checkpoint:      {summary['checkpoint']}")
    else:
        print(f"stopped at step {losses['step']} (saved; --resume goes on)")
    print(f"final loss:      {losses['final_loss']}")
    if summary.get("last_validation"):
        print(f"validation loss: {summary['last_validation']['loss']:.5g}")
    print(
        f"ms per sample:   {summary['ms_per_sample_median']} (median, data loading included;"
        f" making the batch {summary['data_ms_per_sample_median']}); CPU time {summary['cpu_ms_per_sample_median']}"
        f" ms per sample over {summary['threads']} threads"
    )
    print(f"training time:   {losses['seconds']} s over {losses['step']} steps")
    return 0


def main(argv: Sequence[str]) -> int:
    """`graspsim train ARGV` without the rest of the CLI (tests); the command recorded is ARGV's."""
    parser = argparse.ArgumentParser(prog="graspsim")
    add(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["train", *argv])
    args.command_line = shlex.join(["graspsim", "train", *argv])
    return cmd_train(args)
