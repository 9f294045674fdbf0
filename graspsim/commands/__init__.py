"""The command layer: one module per `graspsim` command (two for compare/power and check/replay), each with
COMMANDS ((name, one line on what it does), ...) and `register(sub)`, which adds its parser to the CLI's
subparsers with `set_defaults(func=handler)`; flags.py and common.py hold what the commands share.  graspsim.cli,
the entry point, builds the parser from COMMAND_MODULES; nothing outside this layer imports it.

A new command: a module here with COMMANDS and register, added to COMMAND_MODULES where it should be listed."""

from __future__ import annotations

from types import ModuleType

from graspsim.commands import (
    bench,
    check,
    compare,
    dataset,
    evaluate,
    export,
    objects,
    policies,
    render,
    report,
    run,
    sensitivity,
    show,
    sweep,
    train,
)

# in the order `graspsim --help` lists them
COMMAND_MODULES: tuple[ModuleType, ...] = (
    run,
    show,
    render,
    bench,
    objects,
    policies,
    export,
    sensitivity,
    dataset,
    train,
    evaluate,
    sweep,
    report,
    compare,
    check,
)
# (command, one line on what it does): the top-level description and each command's own
COMMANDS: tuple[tuple[str, str], ...] = tuple(command for module in COMMAND_MODULES for command in module.COMMANDS)
