"""`graspsim report DIR...`: every run below the given folders (one run, a sweep, a folder of runs) as one
report: report.md (tables), PNG plots, and report.html, one self-contained page with a gallery of failures.

The tables and plots come from the journals alone (graspsim.report).  The gallery's images need physics and
rendering, which graspsim.report never does, so this command re-runs each chosen failed attempt from its
run's run.json through graspsim.studies.inspect (as `graspsim show` does), renders the side camera where it
ended, and hands the images to graspsim.report.strip and graspsim.report.html; each image says whether its
re-run ended as the journal says.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspsim.commands.common import checked_policy, writable_out
from graspsim.commands.flags import non_negative_int_arg
from graspsim.errors import SpecError

COMMANDS = (
    ("report", "tables, plots and one self-contained HTML page (with failed attempts) of the runs below folders"),
)
DEFAULT_GALLERY = 12
PLOT_FILES = ("success_by_light.png", "outcomes.png", "per_object.png")  # one per report section, in order


def register(sub: Any) -> None:
    """The `report` subcommand."""
    parser = sub.add_parser("report", description=COMMANDS[0][1])
    parser.add_argument(
        "dirs",
        nargs="+",
        metavar="DIR",
        help="a run directory, or a folder holding run directories (a sweep's): every run below is reported",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="REPORT_DIR",
        help="folder for report.md, report.html and the plots (default: DIR/report for one DIR, else ./report)",
    )
    parser.add_argument(
        "--gallery",
        type=non_negative_int_arg,
        default=DEFAULT_GALLERY,
        metavar="N",
        help="failed attempts re-run and drawn in report.html, spread over categories and runs (0: no gallery)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines and no table: only the files written")
    parser.set_defaults(func=cmd_report)


def _out_dir(args: argparse.Namespace) -> Path:
    if args.out:
        return writable_out(Path(args.out), "--out", folder=True)
    base = Path(args.dirs[0]) / "report" if len(args.dirs) == 1 else Path("report")
    return writable_out(base, "--out", folder=True)


def choose_failures(runs: list[Any], limit: int) -> list[tuple[Any, dict[str, Any]]]:
    """Up to `limit` failed attempts, spread over the outcome categories and the runs: round after round, one
    of each category (in the taxonomy's order), each from the run with the fewest picks so far (the first such
    run, and its first such attempt, on a tie)."""
    from graspsim.scoring import CATEGORIES

    pools = {
        category: [
            (k, rec) for k, run in enumerate(runs) for rec in run.records if rec["outcome"]["category"] == category
        ]
        for category in CATEGORIES[1:]
    }
    picks: Counter[int] = Counter()
    chosen: list[tuple[Any, dict[str, Any]]] = []
    while len(chosen) < limit and any(pools.values()):
        for pool in (p for p in pools.values() if p):
            if len(chosen) == limit:
                break
            k, rec = pool.pop(min(range(len(pool)), key=lambda j: (picks[pool[j][0]], j)))
            picks[k] += 1
            chosen.append((runs[k], rec))
    return chosen


class _Observing:
    """The policy, keeping the observation it was given (what it saw, light and noise included)."""

    def __init__(self, policy: Any) -> None:
        self._policy = policy
        self.observations: list[Any] = []

    def __getattr__(self, name: str) -> Any:  # needs, inputs, name: the policy's own
        return getattr(self._policy, name)

    def predict(self, obs: Any) -> Any:
        self.observations.append(obs)
        return self._policy.predict(obs)


@dataclass
class _Rerunner:
    """Rigs and policies built once per run config and policy, for every gallery attempt that needs them."""

    rigs: dict[str, Any] = field(default_factory=dict)
    policies: dict[str, Any] = field(default_factory=dict)

    def parts(self, run: Any) -> tuple[Any, Any]:
        from graspsim.protocol.request import RunRequest
        from graspsim.protocol.rig import Rig

        request = RunRequest.from_identity(run.identity, str(run.path / "run.json"))
        config_key = json.dumps(run.identity["config"], sort_keys=True)
        policy_key = json.dumps([run.identity["policy"], run.identity["config"]], sort_keys=True)
        if policy_key not in self.policies:  # first: a policy that no longer loads fails before any scene is built
            self.policies[policy_key] = checked_policy(request.policy, request.config)
        if config_key not in self.rigs:
            self.rigs[config_key] = Rig(request.config)
        return request, self.rigs[config_key], self.policies[policy_key]

    def rerun(self, run: Any, index: int) -> tuple[dict[str, Any], np.ndarray, np.ndarray | None, str]:
        """The attempt again: its record, the side camera where it ended, the policy's view, and what that
        view is."""
        from graspsim.studies.inspect import capture_attempt_frames

        request, rig, policy = self.parts(run)
        watched = _Observing(policy)
        record, _frames, ideal_view = capture_attempt_frames(rig, watched, request.seed, index)
        end = _side_view(rig)
        observed = watched.observations[0].rgb if watched.observations else None
        light = request.config.scene.light
        if observed is not None:
            return record, end, np.asarray(observed), f"what the policy observed (light {light})"
        note = "an ideal colour render of the policy's camera (the policy read depth only)"
        return record, end, ideal_view, note if ideal_view is not None else "none: the policy was never asked"


def _side_view(rig: Any) -> np.ndarray:
    """The side camera on the scene as the attempt left it: where it failed (a protective stop halts the
    arm there; a slip or miss ends after the hold)."""
    import mujoco

    from graspsim.studies.inspect import FRAME_H, FRAME_W, SIDE_CAMERA

    renderer = mujoco.Renderer(rig.scene.model, height=FRAME_H, width=FRAME_W)
    try:
        renderer.update_scene(rig.scene.data, camera=rig.scene.model.camera(SIDE_CAMERA).id)
        return renderer.render().copy()
    finally:
        renderer.close()


DARK_MEDIAN = 60  # a side view whose median is darker (levels B to D) is brightened for the reader
DISPLAY_GAMMA = 0.4


def for_display(img: np.ndarray) -> tuple[np.ndarray, bool]:
    """The side view as rendered, or, where it is too dark to read (a low light level lights the scene, not only
    the policy's camera), brightened by a gamma curve; and whether it was."""
    if float(np.median(img)) >= DARK_MEDIAN:  # the median: a bright backdrop leaves the mean of a dark desk high
        return img, False
    lifted = 255.0 * (img.astype(np.float32) / 255.0) ** DISPLAY_GAMMA  # the dark desk lifts most, white stays
    return np.clip(lifted, 0, 255).astype(np.uint8), True


def matches_journal(logged: dict[str, Any], rerun: dict[str, Any]) -> bool:
    """Whether a re-run ended as the journal says: the category and every measurement (as `graspsim show`)."""
    return logged["outcome"] == json.loads(json.dumps(rerun["outcome"]))


def _slug(text: str) -> str:
    """A file-name-safe form of a run's label."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", text).strip("_")[:80]


def make_gallery(runs: list[Any], limit: int, out: Path, log: Any = None) -> tuple[list[Any], list[str]]:
    """Re-run the chosen failures and compose each one's image under out/gallery/: the GalleryItems, and a
    sentence per run that could not be re-run here (its policy no longer loads, say), whose picks are left out."""
    from graspsim.errors import GraspsimError
    from graspsim.report.collect import run_labels

    labels = dict(zip((id(run) for run in runs), run_labels(runs), strict=True))
    rerunner = _Rerunner()
    items, skipped, broken = [], [], set()
    for k, (run, logged) in enumerate(choose_failures(runs, limit)):
        if id(run) in broken:
            continue
        if log:
            log(f"gallery {k + 1}: re-running attempt {logged['index']} of {run.path}")
        try:
            items.append(_gallery_item(rerunner, run, logged, labels[id(run)], out / "gallery" / f"{k + 1:02d}-"))
        except GraspsimError as exc:
            broken.add(id(run))
            skipped.append(f"{labels[id(run)]} could not be re-run here: {' '.join(str(exc).split())}")
    return items, skipped


def _gallery_item(rerunner: _Rerunner, run: Any, logged: dict[str, Any], label: str, stem: Path) -> Any:
    from graspsim.config import AttemptConfig
    from graspsim.report.html import GalleryItem
    from graspsim.report.strip import compose_strip, outcome_cause

    index = int(logged["index"])
    rules = AttemptConfig.from_dict(run.identity["config"]).scoring
    record, end, view, note = rerunner.rerun(run, index)
    image = stem.with_name(f"{stem.name}{_slug(label)}-{index}.png")  # two cells may share a folder name
    end, brighter = for_display(end)
    panel = f"end: {record['outcome']['category']}" + (" (brightened)" if brighter else "")
    compose_strip(logged, [(panel, end)], view, image, rules=rules)
    return GalleryItem(
        run_label=label,
        run_dir=str(run.path),
        index=index,
        target=str((logged.get("scenario") or {}).get("target", "?")),
        category=logged["outcome"]["category"],
        cause=outcome_cause(logged, rules),
        image=image,
        rerun_category=record["outcome"]["category"],
        matches_journal=matches_journal(logged, record),
        view_note=note,
    )


def _plots(runs: list[Any], out: Path) -> dict[str, Path]:
    from graspsim.report.collect import cells, levels_of, per_object, run_labels
    from graspsim.report.markdown import SECTIONS
    from graspsim.report.paper import paper_figures
    from graspsim.report.plots import plot_outcomes, plot_per_object, plot_success_by_light

    grid = cells(runs)
    paper = paper_figures(runs)
    labels = run_labels(runs)
    light, outcomes, objects = (out / name for name in PLOT_FILES)
    plot_success_by_light(grid, levels_of(runs), light, paper)
    plot_outcomes(labels, [run.summary["outcomes"] for run in runs], outcomes)
    plot_per_object(per_object(runs), labels, objects)
    return dict(zip(SECTIONS, (light, outcomes, objects), strict=True))


def cmd_report(args: argparse.Namespace) -> int:
    from graspsim.report.collect import load_runs
    from graspsim.report.html import gallery_note, write_html
    from graspsim.report.markdown import success_table, to_markdown, write_markdown

    out = _out_dir(args)  # before reading anything: a place that cannot be written fails first
    runs = load_runs(args.dirs)
    if not any(run.records for run in runs):
        raise SpecError("command line", "DIR", " ".join(args.dirs), "holds runs without a finished attempt yet")
    out.mkdir(parents=True, exist_ok=True)
    plots = _plots(runs, out)
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    items, skipped = make_gallery(runs, args.gallery, out, log) if args.gallery else ([], [])
    failures = sum(not r["outcome"]["success"] for run in runs for r in run.records)
    note = gallery_note(items, failures, args.gallery, skipped)
    md_note = note + (" The images are in report.html and gallery/." if items else "")
    write_markdown(out / "report.md", runs, {t: p.name for t, p in plots.items()}, md_note)
    write_html(out / "report.html", runs, plots, items, note)
    if not args.quiet:
        print(to_markdown(success_table(runs)))
        print()
    mismatched = [item for item in items if not item.matches_journal]
    if mismatched:
        print(f"note: {len(mismatched)} gallery re-runs did not end as their journal says", file=sys.stderr)
    print(f"wrote {out / 'report.md'}, {out / 'report.html'} and {len(plots)} plots ({len(runs)} runs)")
    return 0
