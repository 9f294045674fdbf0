"""`graspsim sweep`: policies x light levels x interference sets, every cell on the same scenes.

A sweep is a grid of cells.  Each cell is one policy under one light level with one set of interferences
(graspsim.sensors.perturb) added to the base config's own, and each is an ordinary run directory written by
run_protocol, so every run tool (`graspsim show CELL --index 3`, a report) works on a cell.  Every cell runs
attempts 0..N-1 of the same seed: attempt i of one cell and attempt i of another are the same scene (DESIGN
section 5: the light and the interferences draw from streams of their own), so cells are paired, and a
difference between two of them is the light's or the network's, not another draw of scenes.

The sweep directory holds `sweep.json` (what the sweep is: its identity), one folder per cell,
`POLICY/light-LEVEL[+NAME=VALUE+...]/`, and `sweep_summary.json` (every cell's rate, Wilson interval and
outcome counts; no timings, so it is a pure function of the cells' journals).  Started again, a sweep keeps
its finished cells and resumes a half-done one through that cell's journal; a different sweep into the same
directory is refused, naming what differs; more attempts grow every cell, fewer are refused.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import graspsim
from graspsim.atomic import LOCK_FILE, hold, is_temporary, write_json
from graspsim.config import AttemptConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef, load_policy, policy_slug
from graspsim.protocol.journal import DifferentRunError, identity_differences
from graspsim.protocol.request import RunRequest
from graspsim.report.summary import policy_failures, wilson_interval

SWEEP_FILE = "sweep.json"
SWEEP_SUMMARY_FILE = "sweep_summary.json"
NO_INTERFERENCE = "none"  # the name of the empty interference set: the base config as it is
# sweep.json keys a resumed sweep may change (attempts grow) or that follow from the others (cells)
_NOT_COMPARED = ("attempts", "cells")
_PROTOCOL_KEYS = ("name", "file", "sha256")  # what names a protocol file in sweep.json's comparison

Perturbations = tuple[tuple[str, float], ...]
Record = dict[str, Any]


def parse_perturbation_set(text: str, source: str = "--perturb-set") -> Perturbations:
    """`NAME[=VALUE],NAME[=VALUE],...` (applied in that order), or `none`; each checked as --perturb is."""
    from graspsim.sensors.perturb import parse_perturbation

    if text.strip() == NO_INTERFERENCE:
        return ()
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise SpecError("command line", source, text, "expected NAME[=VALUE],... or none")
    parsed = []
    for item in items:
        try:
            parsed.append(parse_perturbation(item, source))
        except SpecError as exc:
            raise SpecError("command line", source, text, f"{item!r}: {exc.reason}") from None
    return tuple(parsed)


def set_label(perturbations: Perturbations) -> str:
    """An interference set as text: `none`, or `gaussian_noise=0.02+salt_pepper=0.04`."""
    if not perturbations:
        return NO_INTERFERENCE
    return "+".join(f"{name}={value:g}" for name, value in perturbations)


policy_folder = policy_slug  # a cell's folder: the policy as `graspsim run` names its default run directory


@dataclass(frozen=True)
class Cell:
    """One policy under one light level with one interference set (on top of the base config's own)."""

    policy: PolicyRef
    light: str
    perturbations: Perturbations

    @property
    def folder(self) -> str:
        """Where the cell's run lives under the sweep directory: POLICY/light-LEVEL[+SET]."""
        extra = "" if not self.perturbations else "+" + set_label(self.perturbations)
        return f"{policy_folder(self.policy)}/light-{self.light}{extra}"

    def identity(self) -> dict[str, Any]:
        return {
            "folder": self.folder,
            "policy": self.policy.spec,
            "light": self.light,
            "perturbations": [list(p) for p in self.perturbations],
        }


@dataclass(frozen=True)
class SweepRequest:
    """What a sweep is.  config is every cell's config but the light and the set's interferences; the sets
    come after config.sensor.perturbations (which every cell has) and the first set is `none` (nothing added)."""

    config: AttemptConfig
    policies: tuple[PolicyRef, ...]
    lights: tuple[str, ...]
    perturbation_sets: tuple[Perturbations, ...] = ((),)
    attempts: int = 200
    seed: int = 0
    protocol: str | Mapping[str, Any] = "adhoc"  # "adhoc", or a protocol file's identity (Protocol.identity())

    def cells(self) -> list[Cell]:
        """Light by light, set by set, policy by policy: consecutive cells share a config (one scene build)."""
        return [
            Cell(policy, light, extra)
            for light in self.lights
            for extra in self.perturbation_sets
            for policy in self.policies
        ]

    def cell_config(self, cell: Cell) -> AttemptConfig:
        """The base config under the cell's light with the cell's interferences added (checked on construction)."""
        sensor = self.config.sensor
        return replace(
            self.config,
            scene=replace(self.config.scene, light=cell.light),
            sensor=replace(sensor, perturbations=(*sensor.perturbations, *cell.perturbations)),
        )

    def cell_request(self, cell: Cell) -> RunRequest:
        return RunRequest(self.cell_config(cell), cell.policy, self.attempts, self.seed, protocol=self.protocol)

    def identity(self) -> dict[str, Any]:
        """What sweep.json holds (as JSON reads it back: tuples are lists)."""
        identity = {
            "protocol": self.protocol if isinstance(self.protocol, str) else dict(self.protocol),
            "seed": self.seed,
            "attempts": self.attempts,
            "policies": [{"spec": p.spec, "args": dict(p.args)} for p in self.policies],
            "lights": list(self.lights),
            "perturbation_sets": [[list(p) for p in extra] for extra in self.perturbation_sets],
            "config": self.config.to_dict(),
            "cells": [cell.identity() for cell in self.cells()],
        }
        return json.loads(json.dumps(identity))


def check_sweep(request: SweepRequest) -> list[Cell]:
    """Refuse, before any directory exists, a grid that cannot run: a cell config its fields refuse, two cells
    in one folder, a policy that does not load or keep its contract (graspsim.policy_check), a scene its object
    set cannot hold.  Each policy is loaded and probed once here; its cells load their own."""
    from graspsim.config import validate_scene
    from graspsim.policy_check import check_policy

    cells = request.cells()
    folders: dict[str, Cell] = {}
    for cell in cells:
        other = folders.setdefault(cell.folder, cell)
        if other is not cell:
            reason = f"{other.policy.spec!r} and {cell.policy.spec!r} would share the folder {cell.folder}"
            raise SpecError("command line", "--policy", cell.policy.spec, reason)
        request.cell_config(cell)
    validate_scene(request.cell_config(cells[0]))
    for policy in request.policies:  # its notes are printed by the first cell's run (runner.validate_request)
        check_policy(load_policy(policy), request.cell_config(cells[0]), policy.spec)
    return cells


class DifferentSweepError(DifferentRunError):
    """A sweep directory holds another sweep: the message names the fields that differ, as a run's does."""

    held = "sweep"


def _comparable(identity: dict[str, Any]) -> dict[str, Any]:
    """What must match to resume: a protocol file by its name, file and hash (its resolved fields are the
    sweep's own config, lights and sets, compared as those, so a difference is named once)."""
    kept = {key: value for key, value in identity.items() if key not in _NOT_COMPARED}
    if isinstance(kept.get("protocol"), dict):
        kept["protocol"] = {key: kept["protocol"].get(key) for key in _PROTOCOL_KEYS}
    return kept


def claim_sweep(out: Path, identity: dict[str, Any]) -> None:
    """Create the sweep directory, or accept it if it holds this sweep with as many attempts or fewer; then
    write sweep.json (atomically: a kill leaves the old or the new one, never half of it).  A folder holding
    anything else (another run's files) is refused rather than mixed with."""
    sweep_file = out / SWEEP_FILE
    if sweep_file.exists():
        try:
            previous = json.loads(sweep_file.read_bytes().decode("utf-8"))
        except ValueError as exc:  # not UTF-8, or not JSON
            raise SpecError(str(sweep_file), SWEEP_FILE, None, f"not valid JSON: {exc}") from None
        if not isinstance(previous, dict):
            raise SpecError(str(sweep_file), SWEEP_FILE, type(previous).__name__, "expected a JSON object")
        differences = identity_differences(_comparable(previous), _comparable(identity))
        if differences:
            raise DifferentSweepError(out, differences)
        before, now = int(previous.get("attempts", 0)), int(identity["attempts"])
        if now < before:
            reason = f"holds a sweep of {before} attempts per cell; a sweep may grow, not shrink (--attempts)"
            raise SpecError(str(out), "--attempts", now, reason)
    else:
        refuse_foreign_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(sweep_file, identity)


def refuse_foreign_folder(out: Path) -> None:
    """A folder that holds no sweep.json but other files (another run's) is refused rather than mixed with; its
    lock file and a killed write's temporary file (graspsim.atomic) are no such files."""
    if (out / SWEEP_FILE).exists() or not out.is_dir():
        return
    ours = {LOCK_FILE, "sweep.tmp"}  # sweep.tmp: an older graspsim's temporary sweep.json
    if any(p.name not in ours and not is_temporary(p) for p in out.iterdir()):
        raise SpecError("command line", "--out", str(out), "is a folder that holds no sweep.json; use another --out")


CellRecordFn = Callable[[Cell, Record], None]


def run_sweep(
    request: SweepRequest,
    out_dir: str | Path,
    workers: int = 1,
    on_record: CellRecordFn | None = None,
    on_start: Callable[[list[Cell]], None] | None = None,
    backend: Any = None,
) -> dict[str, Any]:
    """Run (or resume, or grow) every cell into out_dir/CELL/; returns sweep_summary.json's content (also written).

    Everything is checked (check_sweep) and the directory held (graspsim.atomic.hold: another live sweep into it
    is refused, naming it) and claimed before the first attempt; on_start(cells) is called then.  The sweep
    directory and each cell's run directory are held apart (a cell is a folder below), so the sweep never
    meets its own lock.  on_record(cell, record) is called for every record of every cell, the finished ones of a
    resumed sweep included, so a progress display counts the whole sweep.  backend: where every cell's attempts
    run (a RayBackend, say; its caller closes it), else a kept-Rig backend of `workers`."""
    from graspsim.protocol.backends import kept_rig_backend
    from graspsim.protocol.runner import run_protocol

    out = Path(out_dir)
    cells = check_sweep(request)
    refuse_foreign_folder(out)  # before the lock file exists: a refused folder is left as it was
    with hold(out, "sweep directory"):  # until sweep_summary.json is written; each cell's run holds its own
        claim_sweep(out, request.identity())
        if on_start:
            on_start(cells)
        own = backend is None
        backend = kept_rig_backend(workers) if own else backend  # one for every cell: Rigs kept while configs match
        summaries = []
        try:
            for cell in cells:
                report = None if on_record is None else (lambda rec, cell=cell: on_record(cell, rec))
                summaries.append(
                    run_protocol(request.cell_request(cell), out / cell.folder, on_record=report, backend=backend)
                )
        finally:
            if own:
                backend.close()
        summary = sweep_summary(request, cells, summaries)
        write_json(out / SWEEP_SUMMARY_FILE, summary)
    return summary


# ---- the combined summary ---------------------------------------------------------------------------------


def cell_row(cell: Cell, summary: dict[str, Any]) -> dict[str, Any]:
    """One cell of sweep_summary.json, from its run's summary.json."""
    n, successes = int(summary["attempts"]), int(summary["successes"])
    low, high = wilson_interval(successes, n)
    return {
        "folder": cell.folder,
        "policy": cell.policy.spec,
        "light": cell.light,
        "perturbations": [list(p) for p in cell.perturbations],
        "set": set_label(cell.perturbations),
        "attempts": n,
        "successes": successes,
        "rate": round(successes / n, 4) if n else None,
        "ci95": [round(low, 4), round(high, 4)],
        "outcomes": {category: count for category, count in summary["outcomes"].items() if count},
        "policy_failures": policy_failures(summary),
        "errors": summary.get("errors", [])[:3],
    }


def sweep_summary(request: SweepRequest, cells: list[Cell], summaries: list[dict[str, Any]]) -> dict[str, Any]:
    """sweep_summary.json: the sweep's identity (cells left out: they are the rows) and one row per cell."""
    identity = {key: value for key, value in request.identity().items() if key != "cells"}
    return {
        "graspsim_version": graspsim.__version__,
        "sweep": identity,
        "cells": [cell_row(cell, summary) for cell, summary in zip(cells, summaries, strict=True)],
    }


def failed_cells(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """The cells where more than half the attempts failed in the policy (it raised or predicted nonsense), the
    rule `graspsim run` applies to a run: such a cell measures the policy's failure, not its grasps."""
    return [row for row in summary["cells"] if 2 * row["policy_failures"] > row["attempts"]]


def protocol_name(protocol: str | Mapping[str, Any]) -> str:
    """ "adhoc", or the protocol file's name."""
    return protocol if isinstance(protocol, str) else str(protocol.get("name", "adhoc"))


def _cell_text(row: dict[str, Any]) -> str:
    if not row["attempts"]:
        return "-"
    low, high = row["ci95"]
    return f"{row['successes']}/{row['attempts']} {100 * row['rate']:.1f}% ({100 * low:.0f}-{100 * high:.0f})"


def format_sweep_table(summary: dict[str, Any]) -> str:
    """One table per interference set: a row per policy, a column per light level; each entry is
    successes/attempts, the rate and its Wilson 95 % interval."""
    sweep = summary["sweep"]
    lights = sweep["lights"]
    base = set_label(tuple((str(n), float(v)) for n, v in sweep["config"]["sensor"]["perturbations"]))
    rows: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for row in summary["cells"]:
        rows.setdefault((row["set"], row["policy"]), {})[row["light"]] = row
    width = max([24, *(len(_cell_text(r)) + 2 for r in summary["cells"])])
    name_width = max([8, *(len(p["spec"]) + 2 for p in sweep["policies"])])
    lines = [
        f"sweep: {len(summary['cells'])} cells x {sweep['attempts']} attempts, seed {sweep['seed']}, "
        f"protocol {protocol_name(sweep['protocol'])}; success (Wilson 95 % CI, %)"
        + ("" if base == NO_INTERFERENCE else f"; every cell: {base}")
    ]
    for extra in sweep["perturbation_sets"]:
        label = set_label(tuple((str(n), float(v)) for n, v in extra))
        head = f"{'policy':<{name_width}}" + "".join(f"{lv:<{width}}" for lv in lights)
        lines += ["", f"interference: {label}", head.rstrip()]
        for policy in sweep["policies"]:
            by_light = rows.get((label, policy["spec"]), {})
            entries = "".join(f"{_cell_text(by_light[lv]) if lv in by_light else '-':<{width}}" for lv in lights)
            lines.append(f"{policy['spec']:<{name_width}}{entries}".rstrip())
    return "\n".join(lines)


__all__ = [
    "NO_INTERFERENCE",
    "SWEEP_FILE",
    "SWEEP_SUMMARY_FILE",
    "Cell",
    "DifferentSweepError",
    "SweepRequest",
    "check_sweep",
    "claim_sweep",
    "refuse_foreign_folder",
    "failed_cells",
    "format_sweep_table",
    "parse_perturbation_set",
    "policy_folder",
    "protocol_name",
    "run_sweep",
    "set_label",
    "sweep_summary",
]
