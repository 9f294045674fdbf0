"""Subcommands that live beside their job rather than in graspsim.cli: each module has `add(sub)`, which adds
its parser (with `set_defaults(func=...)`) to the CLI's subparsers; graspsim.cli lists them in COMMANDS."""
