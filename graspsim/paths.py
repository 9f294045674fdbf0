"""Where graspsim finds its shipped files (authored MJCF, object sets, checkpoints)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
ASSETS_DIR = Path(os.environ.get("GRASPSIM_ASSETS", REPO_ROOT / "assets"))
SCENES_DIR = Path(os.environ.get("GRASPSIM_SCENES", REPO_ROOT / "scenes"))
