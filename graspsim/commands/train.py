"""`graspsim train`: train a registered network on a graspsim dataset, as its recipe says (graspsim.training)."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graspsim.errors import SpecError

ABOUT = "train a built-in network on a dataset; checkpoints, resumable, a loss log and curve"


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _non_negative_float(text: str) -> float:
    value = _positive_float(text) if text.strip() not in ("0", "0.0") else 0.0
    return value


def _probability(text: str) -> float:
    value = _non_negative_float(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"a probability lies in [0, 1], got {text}")
    return value


def _zoom_range(text: str) -> tuple[float, float]:
    low, _, high = text.partition("-")
    try:
        values = (float(low), float(high or low))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW-HIGH such as 0.9-1.1, got {text!r}") from None
    if not 0 < values[0] <= values[1]:
        raise argparse.ArgumentTypeError(f"expected 0 < LOW <= HIGH, got {text!r}")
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
    p.add_argument("--split", choices=("image", "object"), default="image", help="which split's train part to use")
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
        type=_non_negative_float,
        default=180.0,
        metavar="DEG",
        help="rotation about the crop centre, uniform in [-DEG, DEG] (180: the full circle)",
    )
    p.add_argument("--zoom", type=_zoom_range, default="0.9-1.1", metavar="LOW-HIGH", help="zoom, uniform")
    p.add_argument(
        "--shift-px", type=_non_negative_float, default=8.0, metavar="PX", help="shift, uniform in [-PX, PX] px"
    )
    p.add_argument("--no-augment", action="store_true", help="no rotation, zoom, shift or interference")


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
        "--checkpoint", default=None, metavar="PATH", help="also write the shippable checkpoint here (assets/weights/)"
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
    p.set_defaults(func=cmd_train)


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
    )


def cmd_train(args: argparse.Namespace) -> int:
    from graspsim.training.trainer import train

    command = getattr(args, "command_line", None) or shlex.join(["graspsim", *sys.argv[1:]])
    settings = settings_from(args, command)
    try:
        summary = train(settings)
    except KeyboardInterrupt:
        print(
            f"graspsim train: stopped; {settings.out / 'last.pt'} holds the last save: add --resume to go on",
            file=sys.stderr,
        )
        raise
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
