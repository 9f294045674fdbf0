"""`graspsim train`: train a registered network on a graspsim dataset, as its recipe says (graspsim.training)."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graspsim import validate
from graspsim.commands.common import writable_file, writable_out
from graspsim.commands.flags import (
    count_arg,
    finite_float,
    flag_type,
    light_levels_arg,
    non_negative_float_arg,
    non_negative_int_arg,
    positive_float_arg,
    probability_arg,
)
from graspsim.errors import SpecError

COMMANDS = (("train", "train a built-in network on a dataset; checkpoints, resumable, a loss log and curve"),)
# what `graspsim` says on Ctrl-C (cli.main): the trainer saves after the current step, and only --resume goes on
INTERRUPTED_HINT = "add --resume to the same command to go on from its last save (RUN_DIR/last.pt)"


def focus_fraction_arg(text: str) -> float:
    """--focus: a share of the input side, at least a tenth."""
    value = probability_arg(text)
    if value < 0.1:
        raise argparse.ArgumentTypeError(f"{text!r}: a window under a tenth of the input holds no object")
    return value


# --rotation-deg: 0 to 180 degrees
rotation_deg_arg = flag_type(
    finite_float,
    lambda value: (
        validate.at_least(0.0)(value) or (None if value <= 180 else "at most 180 (180 is the full circle already)")
    ),
    "a number",
    echo_text=True,
)


def zoom_range_arg(text: str) -> tuple[float, float]:
    """--zoom LOW-HIGH, finite, 0 < LOW <= HIGH."""
    low, _, high = text.partition("-")
    try:
        values = (float(low), float(high or low))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW-HIGH such as 0.9-1.1, got {text!r}") from None
    if not all(math.isfinite(v) for v in values) or not 0 < values[0] <= values[1]:
        raise argparse.ArgumentTypeError(f"expected finite 0 < LOW <= HIGH, got {text!r}")
    return values


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True, metavar="NAME", help="a registered network (graspsim policies)")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset of `graspsim dataset generate`")
    p.add_argument("--epochs", required=True, type=count_arg, metavar="E", help="passes over the training scenes")
    p.add_argument(
        "--lights",
        type=light_levels_arg,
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
    p.add_argument("--limit-scenes", type=count_arg, default=None, metavar="N", help="the first N training scenes")
    p.add_argument(
        "--val-scenes", type=non_negative_int_arg, default=16, metavar="N", help="test scenes for the validation loss"
    )
    p.add_argument("--seed", type=non_negative_int_arg, default=0, help="weights, scene order and augmentation")
    p.add_argument("--batch-size", type=count_arg, default=None, metavar="B", help="default: the recipe's")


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
        type=probability_arg,
        default=0.5,
        metavar="P",
        help="each interference applies to a training sample with this probability",
    )
    p.add_argument(
        "--rotation-deg",
        type=rotation_deg_arg,
        default=180.0,
        metavar="DEG",
        help="rotation about the crop centre, uniform in [-DEG, DEG] (180: the full circle)",
    )
    p.add_argument("--zoom", type=zoom_range_arg, default="0.9-1.1", metavar="LOW-HIGH", help="zoom, uniform")
    p.add_argument(
        "--shift-px", type=non_negative_float_arg, default=8.0, metavar="PX", help="shift, uniform in [-PX, PX] px"
    )
    p.add_argument("--no-augment", action="store_true", help="no rotation, zoom, shift or interference")
    p.add_argument(
        "--focus",
        type=focus_fraction_arg,
        default=0.5,
        metavar="F",
        help="train on windows of this share of the input side around the object (1: the whole crop; validation"
        " always sees the whole crop)",
    )


def register(sub: Any) -> None:
    """The `train` subcommand."""
    p = sub.add_parser("train", description=COMMANDS[0][1])
    _add_data_args(p)
    _add_augmentation_args(p)
    p.add_argument("--out", default=None, metavar="RUN_DIR", help="run folder; default: runs/train/POLICY")
    p.add_argument("--resume", action="store_true", help="go on from RUN_DIR/last.pt (same policy and dataset)")
    p.add_argument("--save-every-s", type=positive_float_arg, default=180.0, metavar="S", help="seconds between saves")
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="PATH",
        help="also write the shippable checkpoint here (graspsim/assets/weights/)",
    )
    p.add_argument("--threads", type=count_arg, default=None, metavar="T", help="torch threads; default: all cores")
    p.add_argument("--device", default="cpu", help="torch device: cpu, or cuda where there is one")
    p.add_argument(
        "--half", action="store_true", help="ship float16 weights (default: only where float32 would pass 10 MB)"
    )
    p.add_argument("--cache-gb", type=positive_float_arg, default=4.0, metavar="GB", help="memory for decoded scenes")
    p.add_argument(
        "--max-steps", type=count_arg, default=None, metavar="N", help="stop (saved, resumable) after N steps"
    )
    p.add_argument(
        "--tensorboard",
        default=None,
        metavar="DIR",
        help="also log losses, learning rate, validation and predicted maps to TensorBoard in this folder"
        " (pip install 'graspsim[tensorboard]'); --resume appends to it",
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
        tensorboard=Path(args.tensorboard) if args.tensorboard else None,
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


def _check_run_folder(settings: Any) -> None:
    """A run folder that can be written; --resume only where a save is (the recipe's stages have their own)."""
    out = writable_out(Path(settings.out), "--out", folder=True)
    saves = [out / "last.pt", *sorted(out.glob("stage*/last.pt"))]
    if settings.resume and not any(save.is_file() for save in saves):
        raise SpecError("command line", "--resume", str(out / "last.pt"), "does not exist: there is nothing to resume")
    if not settings.resume and any(save.exists() for save in saves):
        raise SpecError(
            "command line", "--out", str(out), "holds a run (last.pt): add --resume or choose another --out"
        )
    if settings.checkpoint is not None:
        writable_file(settings.checkpoint, "--checkpoint")
    if settings.tensorboard is not None:
        from graspsim.training.tensorboard_log import check_tensorboard

        check_tensorboard(writable_out(settings.tensorboard, "--tensorboard", folder=True), settings.resume)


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
    _check_run_folder(settings)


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
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["train", *argv])
    args.command_line = shlex.join(["graspsim", "train", *argv])
    return cmd_train(args)
