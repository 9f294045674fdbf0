"""ObjectSpec: one object of a set, built: its geometry, physical ranges and what the oracle needs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from graspsim.robots.gripper import MAX_OPENING_M
from graspsim.scene.objects.decompose import convex_decomposition
from graspsim.scene.objects.geometry import Geometry, Part

MIN_GYRATION_M = 0.008
PAD_LOWEST_M = 0.006  # the jaws' pads reach no lower than this above the table: flatter objects slip under


@dataclass(frozen=True)
class ObjectSpec:
    """An object ready to build.  Ranges (density, friction) are drawn per attempt; a fixed rgba stays."""

    id: str
    family: str
    params: dict[str, float]
    geometry: Geometry = field(repr=False, compare=False)
    density: tuple[float, float]
    friction: tuple[float, float]
    rgba: tuple[float, float, float, float] | None
    palette: tuple[tuple[float, float, float], ...] = ()
    category: str = ""

    @property
    def parts(self) -> tuple[Part, ...]:
        return self.geometry.parts

    @property
    def volume(self) -> float:
        return float(abs(self.geometry.solid.volume))

    @property
    def nominal_density(self) -> float:
        return 0.5 * (self.density[0] + self.density[1])

    @property
    def mass(self) -> float:
        return self.nominal_density * self.volume

    def inertia(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centre of mass, principal moments and their frame (as a quaternion) at the nominal density."""
        solid = self.geometry.solid.copy()
        solid.density = self.nominal_density
        com = np.asarray(solid.center_mass)
        tensor = np.asarray(solid.moment_inertia)
        moments, axes = np.linalg.eigh(tensor)
        if np.linalg.det(axes) < 0:
            axes[:, 0] *= -1
        quat = trimesh.transformations.quaternion_from_matrix(
            np.vstack([np.column_stack([axes, [0, 0, 0]]), [0, 0, 0, 1]])
        )
        # thin rods (a screwdriver's 3 mm shaft) have axial moments so small that a 2 ms step cannot resolve
        # their spin in contact: floor every moment at a fifth of the largest and at m (8 mm)^2
        floor = max(0.2 * float(moments.max()), solid.mass * MIN_GYRATION_M**2)
        return com, np.maximum(moments, floor), quat

    @property
    def vertices(self) -> np.ndarray:
        return np.asarray(self.geometry.solid.vertices)

    @property
    def height(self) -> float:
        return float(self.vertices[:, 2].max())

    def footprint_xy(self) -> np.ndarray:
        """The outline seen from above (convex hull of the solid's vertices, N x 2, object frame)."""
        from scipy.spatial import ConvexHull

        xy = self.vertices[:, :2]
        return xy[ConvexHull(xy).vertices]

    def min_width(self) -> float:
        pts = self.footprint_xy()
        angles = np.linspace(0.0, np.pi, 180, endpoint=False)
        dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return float(np.ptp(pts @ dirs.T, axis=0).min())

    @property
    def extents(self) -> tuple[float, float, float]:
        lo, hi = self.geometry.solid.bounds
        return tuple(float(x) for x in hi - lo)  # type: ignore[return-value]

    @property
    def graspable(self) -> bool:
        """In principle: some horizontal width fits the jaw, and it stands taller than the pads' lowest edge."""
        return self.min_width() < MAX_OPENING_M - 0.005 and self.height >= PAD_LOWEST_M + 0.002

    def describe(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "family": self.family,
            "category": self.category,
            "size": [round(x, 4) for x in self.extents],
            "mass_kg": round(self.mass, 4),
            "graspable": self.graspable,
            "parts": len(self.parts),
        }


def finish_geometry(geometry: Geometry) -> Geometry:
    """Replace a geometry's decompose mesh by its CoACD parts (from the cache when possible)."""
    if geometry.decompose is None:
        return geometry
    parts = [Part("mesh", vertices=v, faces=f) for v, f in convex_decomposition(geometry.decompose)]
    return Geometry(geometry.parts + tuple(parts), geometry.solid, geometry.visual, None)
