"""Where graspsim finds the files it ships: authored MJCF, object sets, trained checkpoints, protocol files.

They are package data under graspsim/assets/, found through importlib.resources, so an editable checkout, a
wheel and `pip install git+...` read the same files from any working directory.  MuJoCo opens MJCF by path, so
the package must live on a file system (not inside a zip): `package_dir()` says so where it does not.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path


def package_dir() -> Path:
    """The installed graspsim package as a directory on disk."""
    root = importlib.resources.files("graspsim")
    if not isinstance(root, Path):
        raise RuntimeError(f"graspsim is installed as {root!r}, not as files on disk; MuJoCo needs its assets as files")
    return root


ASSETS_DIR = Path(os.environ.get("GRASPSIM_ASSETS", package_dir() / "assets"))
OBJECT_SETS_DIR = Path(os.environ.get("GRASPSIM_OBJECT_SETS", ASSETS_DIR / "object_sets"))
PROTOCOLS_DIR = ASSETS_DIR / "protocols"
WEIGHTS_DIR = ASSETS_DIR / "weights"


def shipped_path(path: Path) -> str:
    """A shipped file's path as records show it (`graspsim/assets/...`), the same in a checkout and an install;
    any other file's absolute path."""
    resolved = path.resolve()
    base = package_dir().parent
    return str(resolved.relative_to(base)) if resolved.is_relative_to(package_dir()) else str(resolved)
