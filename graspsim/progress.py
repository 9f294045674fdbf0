"""The progress bar every long job draws: a tqdm bar on stderr, so stdout keeps the tables and the JSON a user
pipes on.  Here, below the command layer, so that the studies (the label agreement, the trainer) and the
commands draw the same bar without a study importing a command.
"""

from __future__ import annotations

import sys
from typing import Any


def progress_bar(total: int | None, quiet: bool, unit: str, **options: Any) -> Any:
    """A tqdm bar on stderr as wide as the terminal, drawn nothing under --quiet; `options` are tqdm's
    (mininterval, initial, desc).  tqdm is imported here, not at the top: `import graspsim` stays light."""
    from tqdm import tqdm

    return tqdm(total=total, disable=quiet, unit=unit, dynamic_ncols=True, file=sys.stderr, **options)


__all__ = ["progress_bar"]
