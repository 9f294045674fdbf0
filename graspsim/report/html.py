"""report.html: one self-contained page (every image inlined as base64, the style in the page, no script, no
font or stylesheet fetched), so it opens offline and can be mailed or attached as one file.

It shows what report.md shows (the tables and the plots) and a gallery of failed attempts: for each, one
image composed by graspsim.report.strip (the outcome banner with its category and cause, the side view at the
moment the attempt ended, the policy's view with its predicted grasp drawn) with words on whether the re-run
that made the image ended as the run's journal says.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass
from pathlib import Path

from graspsim.atomic import write_text
from graspsim.report.collect import Run
from graspsim.report.markdown import (
    SECTIONS,
    Table,
    object_table,
    outcome_table,
    paper_notes,
    setups_text,
    success_table,
)

STYLE = """
body { font-family: sans-serif; margin: 24px; color: #222; max-width: 1400px; }
h1 { font-size: 22px; } h2 { font-size: 18px; margin-top: 28px; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 13px; margin: 8px 0; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; }
th { background: #f0f0f0; } td { white-space: nowrap; } td.num { text-align: right; }
.wide { overflow-x: auto; max-width: 100%; }
img.plot { max-width: 100%; border: 1px solid #ddd; margin: 6px 0; }
.gallery { display: flex; flex-wrap: wrap; gap: 14px; }
figure { margin: 0; width: 580px; border: 1px solid #ddd; padding: 6px; background: #fafafa; }
figure img { width: 100%; }
figcaption { font-size: 12px; line-height: 1.4; }
.bad { color: #b00; font-weight: bold; } .ok { color: #070; }
code { font-size: 11px; background: #eee; padding: 1px 3px; }
.note { font-size: 13px; color: #444; }
"""


@dataclass(frozen=True)
class GalleryItem:
    """One failed attempt of the gallery: which it is, what the journal says, what its re-run gave."""

    run_label: str
    run_dir: str
    index: int
    target: str
    category: str  # the journal's
    cause: str  # graspsim.report.strip.outcome_cause of the journal's record
    image: Path  # the strip PNG composed from the re-run
    rerun_category: str
    matches_journal: bool  # the re-run's outcome equals the journal's, every measurement included
    view_note: str  # what the policy-view panel shows (the observed image, or an ideal render)


def data_uri(path: str | Path) -> str:
    """A PNG file as a data: URI, so the page needs no file beside it."""
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _table_html(table: Table, numeric_from: int = 1) -> str:
    header, rows = table
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = []
    for row in rows:
        cells = [
            f"<td{' class=num' if k >= numeric_from and cell[:1].isdigit() else ''}>{html.escape(cell)}</td>"
            for k, cell in enumerate(row)
        ]
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f'<div class="wide"><table><tr>{head}</tr>{"".join(body)}</table></div>'  # a wide table scrolls alone


def _figure_html(item: GalleryItem) -> str:
    if item.matches_journal:
        rerun = '<span class="ok">re-run ended as in the journal</span>'
    else:
        rerun = (
            f'<span class="bad">re-run ended {html.escape(item.rerun_category)}, the journal says '
            f"{html.escape(item.category)}: not reproduced here</span>"
        )
    show = f"graspsim show {item.run_dir} --index {item.index}"
    return (
        f'<figure><img alt="attempt {item.index} of {html.escape(item.run_label)}" src="{data_uri(item.image)}">'
        f"<figcaption><b>{html.escape(item.run_label)}</b>, attempt {item.index} ({html.escape(item.target)}): "
        f"<b>{html.escape(item.category)}</b>: {html.escape(item.cause)}<br>{rerun}; right panel: "
        f"{html.escape(item.view_note)}<br><code>{html.escape(show)}</code></figcaption></figure>"
    )


def gallery_note(items: list[GalleryItem], failures: int, asked: int, skipped: list[str] | None = None) -> str:
    """The sentence over the gallery: how many failures are shown of how many, how they were made, whether
    every re-run matched its journal, and which runs could not be re-run."""
    if asked == 0:
        return "No gallery: it was turned off (--gallery 0)."
    left_out = " ".join(f"{line}." for line in skipped or [])
    if not items:
        return (
            "No failed attempt to show: every attempt of these runs succeeded. " if failures == 0 else ""
        ) + left_out
    matched = sum(item.matches_journal for item in items)
    return (
        f"{len(items)} of the {failures} failed attempts, spread over the outcome categories and the runs. Each was "
        f"re-run from its run's run.json (as graspsim show does) to render it: {matched} of {len(items)} re-runs "
        "ended exactly as the journal says (category and every measurement). Each image: the outcome and its cause "
        "on top (from the journal), the side camera where the attempt ended on the left (brightened, and labelled "
        "so, where a low light level leaves it too dark to read), the policy's view with its predicted grasp (red "
        "rectangle; the jaws close along its long side) on the right, with the part of the image a map network saw "
        f"outlined in cyan (network window) where its prediction says. {left_out}"
    ).strip()


def _plot_html(title: str, path: Path | None) -> str:
    if path is None:
        return ""
    return f'<img class="plot" alt="{html.escape(title)}" src="{data_uri(path)}">'


def report_html(
    runs: list[Run],
    plots: dict[str, Path],
    items: list[GalleryItem],
    note: str,
) -> str:
    """The whole page as one string: each table with its plot, then the gallery.  `plots` maps the section
    titles (SECTIONS) to PNG files; a missing one is left out."""
    tables = (success_table(runs), outcome_table(runs), object_table(runs))
    notes = "".join(f"<li>{html.escape(note)}</li>" for note in paper_notes(runs))
    sections = "".join(
        f"<h2>{html.escape(title)}</h2>{_table_html(table)}"
        + (f"<p class=note>The papers' figures:</p><ul class=note>{notes}</ul>" if k == 0 and notes else "")
        + _plot_html(title, plots.get(title))
        for k, (title, table) in enumerate(zip(SECTIONS, tables, strict=True))
    )
    gallery = "".join(_figure_html(item) for item in items)
    return (
        "<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>graspsim report</title>"
        f"<style>{STYLE}</style></head><body><h1>graspsim report</h1>"
        f'<p class="note">{len(runs)} run{"s" * (len(runs) != 1)}: {html.escape(setups_text(runs))}. '
        "Intervals are Wilson 95 % score intervals; [low, high] in percent, then successes/attempts.</p>"
        f"{sections}"
        f'<h2>Failed attempts</h2><p class="note">{html.escape(note)}</p><div class="gallery">{gallery}</div>'
        "</body></html>\n"
    )


def write_html(path: str | Path, runs: list[Run], plots: dict[str, Path], items: list[GalleryItem], note: str) -> Path:
    return write_text(path, report_html(runs, plots, items, note))  # whole or not at all (graspsim.atomic)


__all__ = ["GalleryItem", "data_uri", "gallery_note", "report_html", "write_html"]
