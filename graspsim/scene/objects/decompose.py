"""Convex decomposition with CoACD, cached on disk by content hash.

MuJoCo collides each mesh geom as its convex hull, so a non-convex mesh becomes one mesh geom per CoACD
part.  Decomposition takes seconds per mesh; its result is stored under the cache directory
(GRASPSIM_CACHE, default ~/.cache/graspsim) keyed by a hash of the vertices, faces, settings and CoACD's
version, so the second use of an object is a file read.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import trimesh

# coarser than CoACD's defaults (threshold 0.05, resolution 2000, 150 MCTS iterations): a grasp needs the
# outer surface to a few millimetres, not the fine detail, and the coarse setting is 2-3x faster
COACD_SETTINGS = {
    "threshold": 0.06,
    "max_convex_hull": 24,
    "preprocess_mode": "auto",
    "resolution": 1000,
    "mcts_iterations": 60,
    "mcts_max_depth": 2,
    "mcts_nodes": 15,
    "max_ch_vertex": 64,
    "seed": 0,
}


def cache_dir() -> Path:
    return Path(os.environ.get("GRASPSIM_CACHE", Path.home() / ".cache" / "graspsim"))


def mesh_key(mesh: trimesh.Trimesh) -> str:
    import coacd

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).round(9).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(repr(sorted(COACD_SETTINGS.items())).encode())
    h.update(getattr(coacd, "__version__", "1").encode())
    return h.hexdigest()[:32]


class DecompositionStats:
    """Counts of cache hits and CoACD runs in this process (for `graspsim bench` and the notes)."""

    hits = 0
    runs = 0
    seconds = 0.0


def convex_decomposition(mesh: trimesh.Trimesh) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex parts (vertices, faces) of a watertight mesh, from the cache when it holds them."""
    import time

    key = mesh_key(mesh)
    path = cache_dir() / "coacd" / f"{key}.npz"
    if path.exists():
        try:
            with np.load(path) as data:
                n = int(data["count"])
                DecompositionStats.hits += 1
                return [(data[f"v{i}"], data[f"f{i}"]) for i in range(n)]
        except (OSError, KeyError, ValueError):
            path.unlink(missing_ok=True)  # a torn or foreign file: decompose again
    import coacd

    coacd.set_log_level("error")
    start = time.perf_counter()
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **COACD_SETTINGS)
    DecompositionStats.runs += 1
    DecompositionStats.seconds += time.perf_counter() - start
    out = [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int32)) for v, f in parts]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    arrays = {"count": np.array(len(out))}
    for i, (v, f) in enumerate(out):
        arrays[f"v{i}"], arrays[f"f{i}"] = v, f
    np.savez(tmp, **arrays)
    tmp.replace(path)  # atomic: concurrent workers never read half a file
    return out
