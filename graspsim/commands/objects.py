"""`graspsim objects`: the objects of a set (or of every shipped set) as a table or JSON; --sheet draws them."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from graspsim.commands.common import IMAGE_SUFFIXES, image_path, writable_out
from graspsim.errors import SpecError
from graspsim.policy import slug

COMMANDS = (("objects", "list the objects of a set (or of every set); --sheet draws them"),)


def register(sub: Any) -> None:
    """The `objects` subcommand."""
    objs = sub.add_parser("objects", description=COMMANDS[0][1])
    objs.add_argument("--set", default=None, help="object set name or .toml path (default: every shipped set)")
    objs.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    objs.add_argument(
        "--sheet", default=None, metavar="PATH", help="write a contact sheet: FILE.png, or a folder for objects-SET.png"
    )
    objs.set_defaults(func=cmd_objects)


def _sheet_path(sheet: str, set_name: str, several: bool) -> Path:
    """--sheet FILE.png, or a folder; with every set listed, one file per set beside the name given."""
    path = image_path(sheet, f"objects-{slug(Path(set_name).stem)}.png")
    if several and path.suffix.lower() in IMAGE_SUFFIXES and path == Path(sheet):
        path = path.with_name(f"{path.stem}-{slug(Path(set_name).stem)}{path.suffix}")
    return path


def _print_rows(rows: list[dict[str, Any]], as_json: bool) -> None:
    """The objects as JSON (the fields a script needs) or a table."""
    if as_json:
        print(
            json.dumps(
                [{k: r[k] for k in ("id", "family", "size", "graspable", "set", "category", "mass_kg")} for r in rows],
                indent=2,
            )
        )
        return
    print(f"{'set':<12}{'id':<32}{'family':<14}{'size mm':<18}{'mass g':>8}  graspable")
    for r in rows:
        size = "x".join(f"{1000 * s:.0f}" for s in r["size"])
        print(
            f"{r['set']:<12}{r['id']:<32}{r['family']:<14}{size:<18}{1000 * r['mass_kg']:>8.0f}  "
            f"{'yes' if r['graspable'] else 'no'}"
        )


def cmd_objects(args: argparse.Namespace) -> int:
    from graspsim.scene.objects import available_sets, load_object_set

    names = [args.set] if args.set else available_sets()
    if args.sheet:
        writable_out(Path(args.sheet), "--sheet", folder=Path(args.sheet).suffix.lower() not in IMAGE_SUFFIXES)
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
    _print_rows(rows, args.json)
    return 0
