"""Shared shape for the fruit replicas: a sphere perturbed by smooth low-frequency bumps."""

import numpy as np
import trimesh


def lumpy_sphere(radii: tuple[float, float, float], bumps: float, seed: int, dimple: float = 0.0) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = mesh.vertices
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(4, 3))
    phase = rng.uniform(0, 2 * np.pi, 4)
    offset = sum(np.sin(v @ k[i] * 2.0 + phase[i]) for i in range(4)) / 4.0
    scale = 1.0 + bumps * offset
    if dimple:
        scale -= dimple * np.exp(-((v[:, 2] - 1.0) ** 2) / 0.05) + dimple * np.exp(-((v[:, 2] + 1.0) ** 2) / 0.05)
    mesh.vertices = v * scale[:, None] * np.asarray(radii)
    return mesh
