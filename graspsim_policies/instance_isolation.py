"""Isolating one object of the target class (after "A Grasping CNN with Image Segmentation for Mobile Manipulating
Robot", section II-A and Algorithm 1 lines 5-8): the class mask's pixels back-projected with depth, K and
T_world_cam, clustered by K-means on position and colour, split into connected pieces, and the candidate nearest
the camera kept.  The step of graspsim_policies.target_selection between the class mask and the masked images;
TargetConfig holds the settings of both.

Choices where the paper is silent:
- What is clustered (sec. II-A: "point cloud clustering such as K-means"): the RGB-D point cloud, XYZ in world
  metres plus its colour as chromaticity (r, g over r + g + b of the median-filtered image, which a face's
  shading does not change), weighted colour_weight_m = 0.25 m per unit.  Position alone cannot split touching
  boxes of one height: K-means then cuts the union where its Voronoi line falls, not at the seam, and the grasp
  landed across two boxes in rendered piles; with colour the cut follows the seam.
- Number of clusters (sec. II-A says only "K-means"): the smallest K (k_max = 6 at most) whose K-means
  clusters each show the camera no more surface than a square the gripper spans both ways, max_opening_m^2
  (0.085 m for graspsim's parallel gripper: 72.25 cm^2; a pixel at depth z counts z^2 / (fx fy)), and no more
  colour spread (RMS chromaticity) than one object shows: 0.06 (measured on rendered primitives and
  household30: one object 0.02-0.05, two objects 0.03-0.25 apart), or three robust standard deviations of the
  bare table's chromaticity where the sensor is noisier (in dim light one object spreads to 0.1-0.36 and
  colour stops splitting).  Two touching objects of one colour and height have the point set of one larger
  object, so a size prior is unavoidable: if their union shows less than the prior they stay one candidate.
- Each cluster is then split into its 8-connected pieces in the image, the candidate objects: K-means parts
  touching objects, connectivity those apart that one cluster spans (two pens far apart together show less
  surface than the prior).  Pieces under min_component_px are slivers, not candidates.
- Which candidate (Algorithm 1 line 7, "determine the target object"): the one whose centroid is closest to the
  camera, the rule of the paper's experiment 2 (sec. III).  Candidates are numbered by that distance, 0 chosen.
- K-means: k-means++ seeds, best of n_init = 4 by inertia, fitted on at most 4000 points and refined by Lloyd
  iterations on all of them; the generator is seeded from meta["rng_seed"] (0 without it), so an attempt is
  reproducible.
- bbox_org = minAreaRect(Mask_org) (Algorithm 1 line 5) only bounds the points given to K-means; line 8 keeps
  the class-mask pixels of the chosen cluster, so clustering the class mask's own points is the same set
  without the rectangle's background.  Class-mask specks under min_component_px = 30 pixels (segmenter noise)
  are dropped first; pixels of the class with no depth reading join the cluster of their nearest pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from graspsim import Observation
from graspsim.toolkit import gripper_max_opening_m, workspace_mask, world_points


@dataclass(frozen=True)
class TargetConfig:
    """The settings of instance isolation and masking (why each value: this module's docstring, and
    graspsim_policies.target_selection's for g_o, d_o and segmenter_size)."""

    max_opening_m: float = field(default_factory=gripper_max_opening_m)  # the gripper MJCF's widest opening
    k_max: int = 6
    n_init: int = 4
    max_points: int = 4000
    min_component_px: int = 30
    colour_weight_m: float = 0.25  # metres of feature distance per unit of chromaticity
    max_colour_spread: float = 0.06  # chromaticity RMS of one object in normal light (at least)
    g_o: float = 0.0
    d_o: float | None = None  # None: the surface around the object (background_depth)
    segmenter_size: int | None = None  # None: the segmenter sees the full image

    @property
    def max_area_m2(self) -> float:
        """The most surface one object may show: a square the gripper spans both ways."""
        return self.max_opening_m**2


DEFAULT_TARGET_CONFIG = TargetConfig()  # the settings a TargetGraspPolicy runs with unless given others


@dataclass(frozen=True)
class InstanceSelection:
    """The class mask split into candidate objects; candidate 0 (closest to the camera) is the target."""

    class_mask: np.ndarray  # bool (H, W): the class mask after dropping specks
    labels: np.ndarray  # int (H, W): candidate of each class pixel, -1 elsewhere (and for dropped slivers)
    centroids: np.ndarray  # (k, 3) world points, ordered by distance to the camera
    target_mask: np.ndarray  # bool (H, W): labels == 0

    @property
    def k(self) -> int:
        return int(self.centroids.shape[0])


def _assign(points: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d2 = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    labels = d2.argmin(axis=1)
    return labels, d2[np.arange(len(points)), labels]


def _lloyd(points: np.ndarray, centres: np.ndarray, max_iter: int = 100) -> tuple[np.ndarray, np.ndarray, float]:
    for _ in range(max_iter):
        labels, _ = _assign(points, centres)
        new = np.array([points[labels == j].mean(axis=0) if np.any(labels == j) else c for j, c in enumerate(centres)])
        converged = np.allclose(new, centres, rtol=0.0, atol=1e-9)
        centres = new
        if converged:
            break
    labels, d2 = _assign(points, centres)
    return centres, labels, float(d2.sum())


def _kmeans_pp(points: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    centres = [points[rng.integers(len(points))]]
    for _ in range(1, k):
        d2 = _assign(points, np.array(centres))[1]
        total = d2.sum()
        i = rng.integers(len(points)) if total <= 0 else rng.choice(len(points), p=d2 / total)
        centres.append(points[i])
    return np.array(centres)


def kmeans(
    points: np.ndarray, k: int, rng: np.random.Generator, n_init: int = 4, max_points: int = 4000
) -> tuple[np.ndarray, np.ndarray]:
    """K-means of points (N, D): (centres (k, D), labels (N,)).  Best of n_init k-means++ starts on a subsample
    of at most max_points, then Lloyd iterations on every point."""
    fit = points
    if len(points) > max_points:
        fit = points[np.sort(rng.choice(len(points), max_points, replace=False))]
    best: tuple[float, np.ndarray] | None = None
    for _ in range(n_init):
        centres, _, inertia = _lloyd(fit, _kmeans_pp(fit, k, rng))
        if best is None or inertia < best[0]:
            best = (inertia, centres)
    assert best is not None
    centres, labels, _ = _lloyd(points, best[1])
    return centres, labels


def cluster_points(
    features: np.ndarray,
    areas: np.ndarray,
    rng: np.random.Generator,
    config: TargetConfig = TargetConfig(),
    colours: np.ndarray | None = None,
    colour_limit: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The smallest K (k_max at most) whose K-means clusters each hold at most config.max_area_m2 of surface
    (`areas`: each point's share) and, given `colours` (chromaticity, N x 2), no more colour spread than
    colour_limit (default config.max_colour_spread): (centres (K, D), labels (N,)), empty clusters dropped."""
    limit = config.max_colour_spread if colour_limit is None else colour_limit
    k_top = max(1, min(config.k_max, len(features)))
    for k in range(1, k_top + 1):
        centres, labels = kmeans(features, k, rng, config.n_init, config.max_points)
        kept = np.flatnonzero(np.bincount(labels, minlength=k))
        labels = np.searchsorted(kept, labels)
        centres = np.array([features[labels == j].mean(axis=0) for j in range(len(kept))])
        small = np.bincount(labels, weights=areas).max() <= config.max_area_m2
        if small and (colours is None or colour_spread(colours, labels).max() <= limit):
            break
    return centres, labels


def colour_spread(colours: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Per cluster, the RMS distance of its points' chromaticity from their mean (one object: about noise)."""
    spread = np.zeros(int(labels.max()) + 1)
    for j in range(len(spread)):
        c = colours[labels == j]
        spread[j] = float(np.sqrt(((c - c.mean(axis=0)) ** 2).sum(axis=1).mean())) if len(c) else 0.0
    return spread


def chromaticity(obs: Observation) -> np.ndarray:
    """(H, W, 2) r/(r+g+b), g/(r+g+b) of the median-filtered image: the colour of an RGB-D point cloud without
    its shading, which changes across one object's faces."""
    rgb = cv2.medianBlur(np.ascontiguousarray(obs.rgb), 5).astype(np.float64) + 1.0
    return rgb[..., :2] / rgb.sum(axis=-1, keepdims=True)


def colour_noise_limit(obs: Observation, chroma: np.ndarray, class_mask: np.ndarray, floor: float) -> float:
    """The colour spread one object may show: `floor`, or three robust standard deviations of the chromaticity
    of what is not the class (mostly bare table) where the sensor is noisier, as in dim light."""
    c = chroma[workspace_mask(obs) & ~class_mask]
    if len(c) < 100:
        return floor
    mad = np.median(np.abs(c - np.median(c, axis=0)), axis=0)
    return max(floor, 3.0 * 1.4826 * float(np.linalg.norm(mad)))


def drop_specks(mask: np.ndarray, min_px: int) -> np.ndarray:
    """The mask without its connected pieces under min_px pixels (its largest piece if all are that small)."""
    pieces, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    if n == 0:
        return mask.copy()
    sizes = np.bincount(pieces.ravel())[1:]
    keep = np.flatnonzero(sizes >= min_px) + 1
    if keep.size == 0:
        keep = np.array([int(np.argmax(sizes)) + 1])
    return np.isin(pieces, keep)


def isolate_instance(
    obs: Observation, class_mask: np.ndarray, rng: np.random.Generator, config: TargetConfig = TargetConfig()
) -> InstanceSelection:
    """Split the class mask into objects, K-means on its point cloud separating touching ones and connectivity
    those apart; the candidate whose centroid is nearest the camera is the target."""
    mask = drop_specks(np.asarray(class_mask, bool), config.min_component_px)
    rows, cols = np.nonzero(mask & (obs.depth > 0))
    if rows.size == 0:
        raise ValueError("the target class has no pixel with a depth reading")
    points = world_points(obs, rows, cols)
    z = obs.depth[rows, cols].astype(np.float64)
    chroma = chromaticity(obs)
    colours = chroma[rows, cols]
    limit = colour_noise_limit(obs, chroma, mask, config.max_colour_spread)
    features = np.hstack([points, colours * config.colour_weight_m])
    _, labels = cluster_points(features, z**2 / (obs.K[0, 0] * obs.K[1, 1]), rng, config, colours, limit)
    cluster_img = np.full(mask.shape, -1, np.int64)
    cluster_img[rows, cols] = labels
    # class pixels without depth take the cluster of the nearest pixel that has one
    _, (near_r, near_c) = ndimage.distance_transform_edt(cluster_img < 0, return_indices=True)
    cluster_img = np.where(mask, cluster_img[near_r, near_c], -1)
    # each cluster's 8-connected pieces are the candidates; slivers under min_component_px are not
    pieces = np.zeros(mask.shape, np.int64)
    for j in range(int(labels.max()) + 1):
        lab, _ = ndimage.label(cluster_img == j, structure=np.ones((3, 3), bool))
        pieces[lab > 0] = lab[lab > 0] + pieces.max()
    point_piece = pieces[rows, cols]
    ids = np.unique(point_piece)  # pieces with a depth reading
    sizes = np.bincount(pieces.ravel())[ids]
    if (sizes >= config.min_component_px).any():
        ids = ids[sizes >= config.min_component_px]
    centroids = np.array([points[point_piece == i].mean(axis=0) for i in ids])
    order = np.argsort(np.linalg.norm(centroids - obs.T_world_cam[:3, 3], axis=1), kind="stable")
    rank = np.full(int(pieces.max()) + 1, -1, np.int64)
    rank[ids[order]] = np.arange(len(ids))
    label_img = np.where(mask, rank[pieces], -1)
    return InstanceSelection(mask, label_img, centroids[order], label_img == 0)
