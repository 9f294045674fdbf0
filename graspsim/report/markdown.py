"""The report's tables, as rows (for the Markdown file and the HTML page alike) and as Markdown.

Three tables: success with Wilson 95 % intervals per series (policy and interferences) x light level, with the
paper's figure beside where the protocol names one; outcome categories per run; success per object and run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from graspsim.atomic import write_text
from graspsim.report.collect import Run, cells, levels_of, per_object, run_labels
from graspsim.report.paper import paper_figures
from graspsim.scoring import CATEGORIES

SECTIONS = ("Success per policy and light level", "Outcome categories per run", "Success per object")
Table = tuple[list[str], list[list[str]]]  # header, rows
MISSING = "—"


def rate_text(row: dict[str, Any]) -> str:
    """ "84.5 % [78.8, 88.9] (169/200)": the rate, its Wilson 95 % interval in percent, and the counts."""
    if not row["attempts"]:
        return MISSING
    lo, hi = row["ci95"]
    return f"{row['rate'] * 100:.1f} % [{lo * 100:.1f}, {hi * 100:.1f}] ({row['successes']}/{row['attempts']})"


def success_table(runs: list[Run]) -> Table:
    """Rows: series, then the papers' rows of their own; columns: light levels in order, and the paper's
    figure where a protocol names one."""
    grid = cells(runs)
    levels = levels_of(runs)
    papers = paper_figures(runs)
    header = ["policy", *levels] + (["paper's figure"] if papers else [])
    rows = []
    for series in dict.fromkeys(s for s, _ in grid):
        row = [series] + [rate_text(grid[(series, lv)].rate) if (series, lv) in grid else MISSING for lv in levels]
        if papers:
            row.append("; ".join(f.text for f in papers if f.row == series and not f.own_row) or MISSING)
        rows.append(row)
    for name in dict.fromkeys(f.row for f in papers if f.own_row):
        texts = "; ".join(f.text for f in papers if f.row == name)
        rows.append([name, *(MISSING for _ in levels), texts])
    return header, rows


def paper_notes(runs: list[Run]) -> list[str]:
    """Where each paper figure comes from, in the protocol's words."""
    return [
        f"{f.row}: {f.text}" + (f": {f.note}" if f.note else "") + (f" ({f.source})" if f.source else "")
        for f in paper_figures(runs)
        if f.note or f.source
    ]


def shown_categories(runs: list[Run]) -> list[str]:
    """The categories any run has, in the taxonomy's order."""
    return [c for c in CATEGORIES if any(run.summary["outcomes"].get(c, 0) for run in runs)]


def outcome_table(runs: list[Run]) -> Table:
    """Rows: runs; columns: attempts, then a count per outcome category any run has, then the folder."""
    categories = shown_categories(runs)
    header = ["run", "attempts", *categories, "directory"]
    rows = [
        [
            label,
            str(run.summary["attempts"]),
            *(str(run.summary["outcomes"].get(c, 0)) for c in categories),
            str(run.path),
        ]
        for run, label in zip(runs, run_labels(runs), strict=True)
    ]
    return header, rows


def object_table(runs: list[Run]) -> Table:
    """Rows: objects; columns: runs; each cell successes/attempts and the rate."""
    labels = run_labels(runs)
    table = per_object(runs)
    rows = []
    for name, by_run in table.items():
        cells_text = []
        for label in labels:
            row = by_run.get(label)
            cells_text.append(f"{row['successes']}/{row['attempts']} ({row['rate'] * 100:.0f} %)" if row else MISSING)
        rows.append([name, *cells_text])
    return ["object", *labels], rows


def _escape(text: str) -> str:
    return text.replace("|", "\\|")


def to_markdown(table: Table) -> str:
    header, rows = table
    lines = ["| " + " | ".join(_escape(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_escape(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def setups_text(runs: list[Run]) -> str:
    """What the runs are, besides their cells: robot, objects, seed and every non-default field."""
    setups = list(dict.fromkeys(run.setup for run in runs))
    seeds = sorted({run.identity.get("seed") for run in runs}, key=str)
    return "; ".join(setups) + f"; seed{'s' * (len(seeds) > 1)} {', '.join(map(str, seeds))}"


def report_markdown(runs: list[Run], plots: dict[str, str], gallery_note: str = "") -> str:
    """report.md: each table with its plot (`plots`: section title -> file name relative to the report folder)
    and, if given, a sentence on the gallery of failures (which lives in report.html)."""
    parts = [
        "# graspsim report",
        "",
        f"{len(runs)} run{'s' * (len(runs) != 1)}: {setups_text(runs)}. Intervals are Wilson 95 % score intervals.",
        "",
    ]
    tables = (success_table(runs), outcome_table(runs), object_table(runs))
    notes = ["The papers' figures:", "", *(f"- {note}" for note in paper_notes(runs))] if paper_notes(runs) else []
    for k, (title, table) in enumerate(zip(SECTIONS, tables, strict=True)):
        parts += [f"## {title}", "", to_markdown(table), ""]
        parts += [*notes, ""] if k == 0 and notes else []
        parts += [f"![{title}]({plots[title]})", ""] if title in plots else []
    if gallery_note:
        parts += ["## Failed attempts", "", gallery_note, ""]
    return "\n".join(parts)


def write_markdown(path: str | Path, runs: list[Run], plots: dict[str, str], gallery_note: str = "") -> Path:
    return write_text(path, report_markdown(runs, plots, gallery_note))  # whole or not at all (graspsim.atomic)


__all__ = [
    "SECTIONS",
    "Table",
    "object_table",
    "outcome_table",
    "paper_notes",
    "rate_text",
    "report_markdown",
    "setups_text",
    "shown_categories",
    "success_table",
    "to_markdown",
    "write_markdown",
]
