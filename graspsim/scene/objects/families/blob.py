"""Blob: EGAD-like random shapes, a noise-perturbed icosphere; complexity 0 (nearly a sphere) to 1 (lumpy,
non-convex, decomposed by CoACD)."""

import numpy as np
import trimesh

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, mesh_geometry

_PALETTE = ((0.6, 0.6, 0.65), (0.45, 0.55, 0.7), (0.7, 0.55, 0.45))


def build(size: float, complexity: float, shape_seed: float) -> Geometry:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = mesh.vertices
    rng = np.random.default_rng(int(shape_seed))
    octaves = 1 + int(round(3 * complexity))
    offset = np.zeros(len(v))
    for o in range(octaves):
        k = rng.normal(size=(3, 3)) * (1.5 + 1.5 * o)
        phase = rng.uniform(0, 2 * np.pi, 3)
        offset += sum(np.sin(v @ k[i] + phase[i]) for i in range(3)) / (3.0 * (1 + o))
    stretch = 1.0 + 0.4 * complexity * rng.uniform(-1, 1, 3)
    shaped = v * (1.0 + 0.35 * complexity * offset)[:, None] * stretch
    shaped[:, 2] = np.maximum(shaped[:, 2], -0.55)  # a flattened base it rests on, as a pebble does
    mesh.vertices = shaped * (size / 2)
    trimesh.repair.fix_normals(mesh)
    return mesh_geometry(mesh, convex=complexity < 0.2)


FAMILY = register(
    Family(
        "blob",
        "blob",
        {"size": (0.04, 0.08), "complexity": (0.0, 1.0), "shape_seed": (0, 10**6)},
        build,
        (400, 900),
        (0.5, 0.9),
        _PALETTE,
        "random EGAD-like shape",
    )
)
