"""A training run's loss log (RUN_DIR/loss.csv) and its curve (RUN_DIR/loss.png).

loss.csv has one row per training step and per validation: split, epoch, step, loss, its parts, seconds.  It
is appended a row at a time, so a killed run keeps what it logged; a resumed run drops the rows after its last
save, which the resumed steps write again.
"""

from __future__ import annotations

import csv
import statistics
from pathlib import Path
from typing import Any

import numpy as np

from graspsim.atomic import replacing, write_failed


class LossLog:
    """loss.csv, kept in memory as well for the plot; a resumed run drops the rows after its last save, and a
    validation row at the saved step where that save came before the epoch's end (its validation runs again)."""

    def __init__(self, path: Path, keep_until_step: int | None, epoch_ended: bool = True) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self.fields: list[str] | None = None
        if keep_until_step is not None and path.is_file():
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                self.fields = list(reader.fieldnames or [])
                self.rows = [
                    r
                    for r in reader
                    if int(r["step"]) < keep_until_step
                    or (int(r["step"]) == keep_until_step and (epoch_ended or r["split"] != "validation"))
                ]
            self._rewrite()
        elif path.exists():
            path.unlink()

    def _rewrite(self) -> None:
        with replacing(self.path) as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.fields or [])
            writer.writeheader()
            writer.writerows(self.rows)

    def add(self, split: str, epoch: int, step: int, losses: dict[str, float], seconds: float) -> None:
        row = {"split": split, "epoch": epoch, "step": step, **losses, "seconds": round(seconds, 3)}
        if self.fields is None:
            self.fields = list(row)
            self._rewrite()
        self.rows.append(row)
        try:  # an append stays an append: a row at a time
            with self.path.open("a", newline="") as f:
                csv.DictWriter(f, self.fields, extrasaction="ignore").writerow(row)
        except OSError as exc:
            raise write_failed(self.path, exc, "the rows written before are kept", "append to") from None

    def series(self, split: str) -> tuple[list[int], list[float]]:
        chosen = [r for r in self.rows if r["split"] == split]
        return [int(r["step"]) for r in chosen], [float(r["loss"]) for r in chosen]


def last_epoch_loss(log: LossLog | None) -> float | None:
    """The mean training loss over the last completed (or current) epoch's logged steps."""
    rows = [r for r in (log.rows if log else []) if r["split"] == "train"]
    if not rows:
        return None
    last = int(rows[-1]["epoch"])
    return statistics.fmean(float(r["loss"]) for r in rows if int(r["epoch"]) == last)


def plot_losses(log: LossLog, path: Path, title: str) -> None:
    """Training loss per step (and its running mean) and validation loss per epoch, against step."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    steps, losses = log.series("train")
    val_steps, val_losses = log.series("validation")
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    if steps:
        ax.plot(steps, losses, color="tab:blue", alpha=0.3, linewidth=0.8, label="training (per step)")
        window = max(1, min(50, len(losses) // 10))
        running = np.convolve(losses, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1 :], running, color="tab:blue", label=f"training (mean of {window})")
    if val_steps:
        ax.plot(val_steps, val_losses, "o-", color="tab:orange", label="validation (unaugmented)")
    values = losses + val_losses
    if values and min(values) > 0 and max(values) > 10 * min(values):
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with replacing(path) as tmp:
            fig.savefig(tmp)
    finally:
        plt.close(fig)


__all__ = ["LossLog", "last_epoch_loss", "plot_losses"]
