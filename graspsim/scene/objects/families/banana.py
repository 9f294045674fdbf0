"""Banana: a tapered tube bent along an arc, lying on its side."""

import numpy as np
import trimesh

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, mesh_geometry

_PALETTE = ((0.95, 0.85, 0.25), (0.85, 0.8, 0.3))


def build(length: float, radius: float, bend: float) -> Geometry:
    rings, sides = 24, 14
    s = np.linspace(-0.5, 0.5, rings)
    # centre line: an arc of the given bend (radians end to end) in the x-y plane
    arc_r = length / max(bend, 1e-3)
    phi = s * bend
    centre = np.column_stack([arc_r * np.sin(phi), arc_r * (1 - np.cos(phi)), np.zeros(rings)])
    taper = radius * (0.35 + 0.65 * np.sqrt(np.clip(1 - (2 * s) ** 2, 0.0, 1.0)))
    tangent = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(rings)])
    normal = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros(rings)])
    up = np.array([0.0, 0.0, 1.0])
    theta = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    verts = []
    for i in range(rings):
        for t in theta:
            verts.append(centre[i] + taper[i] * (np.cos(t) * normal[i] + np.sin(t) * up))
    verts = np.array(verts + [centre[0] - 0.004 * tangent[0], centre[-1] + 0.004 * tangent[-1]])
    faces = []
    for i in range(rings - 1):
        for j in range(sides):
            a, b = i * sides + j, i * sides + (j + 1) % sides
            c, d = a + sides, b + sides
            faces += [[a, c, b], [b, c, d]]
    start, end = len(verts) - 2, len(verts) - 1
    for j in range(sides):
        faces.append([start, j, (j + 1) % sides])
        last = (rings - 1) * sides
        faces.append([end, last + (j + 1) % sides, last + j])
    mesh = trimesh.Trimesh(verts, np.array(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh_geometry(mesh)


FAMILY = register(
    Family(
        "banana",
        "fruit",
        {"length": (0.15, 0.2), "radius": (0.015, 0.02), "bend": (0.6, 1.2)},
        build,
        (900, 1050),
        (0.5, 0.8),
        _PALETTE,
        "banana (replica), lying",
    )
)
