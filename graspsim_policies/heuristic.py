"""The classical principal-axis grasp (Suzuki and Oka; Zapata-Impata et al.; as reviewed in section 2.1 of
"Grasp Detection with Hierarchical Multi-Scale Feature Fusion and Inverted Shuffle Residual").

Extract the supporting plane from the point cloud with RANSAC, take the points above it as objects, cluster
them (connected regions in the image), and for the chosen cluster compute the centre and the principal axis
by PCA; the grasp closes along the cross product of the principal axis and the plane normal (across the
object's minor axis) through the centre, with the opening the cluster's extent in that direction plus a
margin.  It needs only depth, K and the image.
"""

from __future__ import annotations

import cv2
import numpy as np

from graspsim import GraspPrediction, Observation
from graspsim.toolkit import camera_points, grasp_across, workspace_box, workspace_mask


def fit_plane_ransac(points: np.ndarray, rng: np.random.Generator, iters: int, threshold: float) -> np.ndarray:
    """(n, d) with n . p + d = 0, |n| = 1, n facing the camera (origin), refined on the inliers by SVD."""
    best, best_count = None, -1
    for _ in range(iters):
        a, b, c = points[rng.integers(0, len(points), 3)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        count = int(np.count_nonzero(np.abs(points @ n - n @ a) < threshold))
        if count > best_count:
            best, best_count = (n, -n @ a), count
    if best is None:
        raise ValueError("no plane found")
    n, d = best
    inliers = points[np.abs(points @ n + d) < threshold]
    centroid = inliers.mean(axis=0)
    n = np.linalg.svd(inliers - centroid, full_matrices=False)[2][-1]
    d = -n @ centroid
    if d < 0:  # orient the normal towards the camera: the origin is on the positive side
        n, d = -n, -d
    return np.append(n, d)


class PrincipalAxisPolicy:
    name = "heuristic"
    needs = frozenset({"depth"})
    inputs = "depth"  # no RGB is rendered for it

    def __init__(
        self,
        height_threshold_m: float = 0.008,
        min_blob_px: int = 40,
        margin_m: float = 0.02,
        choose: str = "largest",
        ransac_iters: int = 100,
        sample_stride: int = 4,
    ) -> None:
        if choose not in ("largest", "nearest_centre"):
            raise ValueError(f"choose must be 'largest' or 'nearest_centre', got {choose!r}")
        self.height_threshold_m = height_threshold_m
        self.min_blob_px = min_blob_px
        self.margin_m = margin_m
        self.choose = choose
        self.ransac_iters = ransac_iters
        self.sample_stride = sample_stride

    def predict(self, obs: Observation) -> GraspPrediction:
        depth, K = obs.depth, obs.K
        pts = camera_points(depth, K)
        valid = depth > 0
        region = workspace_mask(obs)
        s = self.sample_stride
        sample = pts[::s, ::s][(valid & region)[::s, ::s]]
        rng = np.random.default_rng(obs.meta.get("rng_seed", 0))
        plane = fit_plane_ransac(sample, rng, self.ransac_iters, threshold=0.004)
        n, d = plane[:3], plane[3]
        height = pts @ n + d  # distance above the plane, towards the camera
        mask = (valid & region & (height > self.height_threshold_m)).astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        blobs = [i for i in range(1, count) if stats[i, cv2.CC_STAT_AREA] >= self.min_blob_px]
        if not blobs:
            raise ValueError("no object above the table")
        if self.choose == "largest":
            blob = max(blobs, key=lambda i: stats[i, cv2.CC_STAT_AREA])
        else:
            u0, v0, u1, v1 = workspace_box(obs)
            centre = np.array([0.5 * (u0 + u1), 0.5 * (v0 + v1)])
            blob = min(blobs, key=lambda i: float(np.linalg.norm(centroids[i] - centre)))
        obj = pts[labels == blob]
        # PCA in the plane: project the object's points onto the plane, principal axis of their spread
        on_plane = obj - np.outer(obj @ n + d, n)
        centre3 = obj.mean(axis=0)
        e1 = np.cross(n, [1.0, 0.0, 0.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(n, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        xy = np.column_stack([(on_plane - on_plane.mean(axis=0)) @ e1, (on_plane - on_plane.mean(axis=0)) @ e2])
        cov = np.cov(xy.T)
        evals, evecs = np.linalg.eigh(cov)
        major = evecs[:, 1][0] * e1 + evecs[:, 1][1] * e2
        closing = np.cross(major, n)  # across the minor axis, in the plane
        closing /= np.linalg.norm(closing)
        extent = float(np.ptp(on_plane @ closing))
        opening = extent + self.margin_m
        ends = np.stack([centre3 + 0.5 * opening * closing, centre3 - 0.5 * opening * closing, centre3])
        uvw = ends @ K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
        return grasp_across(uv[2], uv[0], uv[1], quality=float(stats[blob, cv2.CC_STAT_AREA]))
