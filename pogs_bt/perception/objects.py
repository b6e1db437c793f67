"""Objects from grouping embeddings: clustering, 3D clean-up, automatic frames, labels.

* Gaussians whose embedding sits near the background vector, or that lie on the table,
  are background. The rest that are not faint are clustered with HDBSCAN (the
  ``hdbscan`` package when installed, 6x faster than scikit-learn's on this data;
  scikit-learn's otherwise) on at most ``max_cluster_points`` of them; every other
  candidate, faint ones included, joins the nearest cluster in embedding space, or the
  background when none is close.
* Each cluster keeps its largest 3D connected component (DBSCAN on the means), plus
  parts at least a twentieth of it (legs joined thinly to a top), so a stray speck on
  the far side of the table never stretches an object.
* The object frame is chosen without a person: origin at the centroid, z along world
  up, x along the major horizontal axis, its sign fixed by the skew of the footprint
  (the heavier side is +x), so the same shape gets the same frame however it lies.
* Labels: each object takes the majority label of the masks its visible Gaussians
  project into (depth-tested against the view, so occluded Gaussians do not vote).

numpy/torch only here, scikit-learn and hdbscan imported lazily.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np


@dataclass
class SceneObject:
    """One object of the scene model. ``T_world_obj`` is its frame at scan time."""

    id: int
    name: str
    label: str
    indices: np.ndarray  # Gaussian indices
    T_world_obj: np.ndarray  # (4, 4)
    size: np.ndarray  # (3,) extents along the object's axes, m
    label_votes: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict:
        """Plain data for the blackboard, metrics and the model's metadata."""
        return {
            "id": self.id,
            "name": self.name,
            "label": self.label,
            "gaussians": len(self.indices),
            "T_world_obj": np.round(self.T_world_obj, 6).tolist(),
            "size": np.round(self.size, 4).tolist(),
        }


@dataclass
class ClusterConfig:
    background_distance: float = 0.5  # embeddings closer than this to the background vector
    min_height: float = 0.002  # Gaussians lower than this above the table are table
    min_opacity: float = 0.05
    max_cluster_points: int = 6000
    min_cluster_fraction: float = 0.01  # HDBSCAN min_cluster_size, of the clustered points
    min_cluster_size: int = 25
    join_distance: float = 0.6  # embedding distance to join the nearest cluster
    component_eps: float = 0.012  # m: 3D connectivity within an object
    min_object_gaussians: int = 40
    # an object is its opaque core and what lies near it: a faint Gaussian farther than
    # core_distance from every member above core_opacity is a floater (background)
    core_opacity: float = 0.5
    core_distance: float = 0.03  # m
    seed: int = 0


def _hdbscan(x: np.ndarray, min_cluster_size: int) -> np.ndarray:
    """HDBSCAN labels, the same every run: the ``hdbscan`` package's default approximate
    spanning tree can differ between runs on the same data (scikit-learn-contrib/hdbscan
    #326), and one CI run of the grouping test found 4 objects where every other run,
    alone or after the same tests, found 3. The exact tree costs little at our sizes
    (at most ``max_cluster_points``)."""
    try:
        import hdbscan

        return hdbscan.HDBSCAN(
            min_cluster_size=min_cluster_size,
            min_samples=5,
            approx_min_span_tree=False,
            core_dist_n_jobs=1,
        ).fit_predict(x)
    except ImportError:
        from sklearn.cluster import HDBSCAN

        return HDBSCAN(min_cluster_size=min_cluster_size, min_samples=5).fit_predict(x)


def _largest_component(points: np.ndarray, eps: float) -> np.ndarray:
    """The largest 3D connected part; connectivity at ``eps`` or 2.5x the typical spacing
    of the points, whichever is larger (sparse Gaussians on a big object stay one part)."""
    from scipy.spatial import cKDTree
    from sklearn.cluster import DBSCAN

    if len(points) < 3:
        return np.ones(len(points), bool)
    spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
    lab = DBSCAN(eps=max(eps, 2.5 * spacing), min_samples=3).fit_predict(points)
    good = lab[lab >= 0]
    if len(good) == 0:
        return np.ones(len(points), bool)
    sizes = np.bincount(good)
    # the largest part, and any part at least a twentieth of the object (a shelf's legs
    # meet its top in thin joints); stray specks go
    keep = np.flatnonzero(sizes >= max(sizes.max(), 1) * 0.05)
    return np.isin(lab, keep)


def _near_core(points: np.ndarray, opacities: np.ndarray, opacity: float, distance: float):
    """Which points lie within ``distance`` of the opaque ones (those above ``opacity``).

    Measured on a 35-view iron_shelf model: of the Gaussians the clustering gave to
    objects but that lie more than 3 cm from any true surface, most (median opacity
    0.06) float in the air beside the objects, carried in by embeddings that look like
    the object's. Keeping only those near the opaque core raised the adjusted Rand index
    over all Gaussians from 0.889 to 0.934; 91% of the Gaussians it moved were truly
    background. (Opaque members are their own core: only faint ones can go.)"""
    from scipy.spatial import cKDTree

    core = opacities > opacity
    if core.sum() < 3:
        return np.ones(len(points), bool)
    dist, _ = cKDTree(points[core]).query(points, distance_upper_bound=distance)
    return dist <= distance


def cluster_gaussians(
    means: np.ndarray,
    embeddings: np.ndarray,
    opacities: np.ndarray,
    background: np.ndarray,
    table_z: float,
    config: ClusterConfig | None = None,
) -> np.ndarray:
    """Object index per Gaussian (0, 1, ...; -1 background), largest object first."""
    c = config or ClusterConfig()
    n = len(means)
    out = np.full(n, -1, dtype=np.int64)
    d_bg = np.linalg.norm(embeddings - background, axis=1)
    cand = np.flatnonzero((d_bg > c.background_distance) & (means[:, 2] > table_z + c.min_height))
    # clusters are found on the Gaussians that show; faint ones join them afterwards
    solid = cand[opacities[cand] > c.min_opacity]
    if len(solid) < c.min_object_gaussians:
        return out
    rng = np.random.default_rng(c.seed)
    sample = (
        solid
        if len(solid) <= c.max_cluster_points
        else rng.choice(solid, c.max_cluster_points, replace=False)
    )
    mcs = max(c.min_cluster_size, int(c.min_cluster_fraction * len(sample)))
    lab = _hdbscan(embeddings[sample], mcs)
    ids = sorted(set(lab.tolist()) - {-1})
    if not ids:
        return out
    centres = np.stack([embeddings[sample[lab == k]].mean(0) for k in ids])
    centres /= np.linalg.norm(centres, axis=1, keepdims=True).clip(min=1e-9)
    d = np.linalg.norm(embeddings[cand][:, None, :] - centres[None], axis=-1)
    nearest = d.argmin(1)
    joined = d[np.arange(len(cand)), nearest] < c.join_distance
    assign = np.where(joined, nearest, -1)
    objects = []
    for k in range(len(ids)):
        members = cand[assign == k]
        if len(members) < c.min_object_gaussians:
            continue
        keep = _largest_component(means[members], c.component_eps)
        members = members[keep]
        members = members[
            _near_core(means[members], opacities[members], c.core_opacity, c.core_distance)
        ]
        if len(members) >= c.min_object_gaussians:
            objects.append(members)
    objects.sort(key=len, reverse=True)
    for k, members in enumerate(objects):
        out[members] = k
    return out


def object_frame(
    points: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``T_world_obj`` (z up, x along the major horizontal axis, sign by skew) and the extents."""
    w = np.ones(len(points)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    centre = (points * w[:, None]).sum(0)
    xy = points[:, :2] - centre[:2]
    cov = (xy * w[:, None]).T @ xy
    _evals, evecs = np.linalg.eigh(cov)
    x = evecs[:, 1]
    proj = xy @ x
    skew = float((w * proj**3).sum())
    if abs(skew) < 1e-9:  # symmetric footprint: any fixed rule is as good
        skew = x[0] if abs(x[0]) > 1e-9 else x[1]
    if skew < 0:
        x = -x
    ex = np.array([x[0], x[1], 0.0])
    ez = np.array([0.0, 0.0, 1.0])
    ey = np.cross(ez, ex)
    T = np.eye(4)
    T[:3, :3] = np.stack([ex, ey, ez], axis=1)
    T[:3, 3] = centre
    local = (points - centre) @ T[:3, :3]
    size = local.max(0) - local.min(0)
    return T, size


@dataclass
class MaskEvidence:
    """What the 2D masks say about one cluster of Gaussians."""

    labels: dict[str, float]  # per label: the fraction of visible samples inside its masks
    covered: float  # fraction of visible samples inside any mask (labelled or not)
    samples: int  # visible (depth-tested) samples the fractions are over


def vote_labels(
    points: np.ndarray,
    views: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, list[np.ndarray], list[str]]],
    depth_tolerance: float = 0.02,
    max_points: int = 400,
    seed: int = 0,
) -> dict[str, float]:
    """Label votes for one object: the fraction of its visible projected points per label.

    ``views``: (K, T_world_camera, depth or None, masks, labels) per view.
    """
    return mask_evidence(points, views, depth_tolerance, max_points, seed).labels


def mask_evidence(
    points: np.ndarray,
    views: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, list[np.ndarray], list[str]]],
    depth_tolerance: float = 0.02,
    max_points: int = 400,
    seed: int = 0,
) -> MaskEvidence:
    """Project a cluster into every masked view; count where its visible points land.

    A point only counts in a view where the view's depth agrees with it (else something
    hides it there, and whatever mask covers that pixel belongs to the occluder).
    """
    rng = np.random.default_rng(seed)
    if len(points) > max_points:
        points = points[rng.choice(len(points), max_points, replace=False)]
    votes: Counter[str] = Counter()
    total = covered = 0
    for K, T, depth, masks, labels in views:
        if not masks:
            continue
        h, w = masks[0].shape
        cam = (points - T[:3, 3]) @ T[:3, :3]
        z = cam[:, 2]
        ok = z > 0.05
        u = np.round(K[0, 0] * cam[:, 0] / np.where(ok, z, 1) + K[0, 2]).astype(int)
        v = np.round(K[1, 1] * cam[:, 1] / np.where(ok, z, 1) + K[1, 2]).astype(int)
        ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
        if depth is not None:
            dz = np.zeros_like(z)
            dz[ok] = depth[v[ok], u[ok]]
            ok &= (dz > 0) & (np.abs(dz - z) < depth_tolerance)
        if not ok.any():
            continue
        total += int(ok.sum())
        inside = np.zeros(int(ok.sum()), bool)
        for m, lab in zip(masks, labels, strict=True):
            hit = m[v[ok], u[ok]]
            inside |= hit
            if lab:
                votes[lab] += int(hit.sum())
        covered += int(inside.sum())
    n = max(total, 1)
    return MaskEvidence({k: c / n for k, c in votes.most_common()}, covered / n, total)


def build_objects(
    means: np.ndarray,
    opacities: np.ndarray,
    object_ids: np.ndarray,
    views: list | None = None,
    min_mask_coverage: float = 0.3,
) -> list[SceneObject]:
    """Scene objects from per-Gaussian object indices, with frames and voted labels.

    With masked ``views``, a cluster that the masks see as background (fewer than
    ``min_mask_coverage`` of its visible points inside any mask: floaters, a patch of
    table the grouping field split off) is not an object; its entries in ``object_ids``
    are set to -1 in place, so it renders as part of the static background.
    """
    objects: list[SceneObject] = []
    for k in sorted(set(object_ids.tolist()) - {-1}):
        idx = np.flatnonzero(object_ids == k)
        votes: dict[str, float] = {}
        if views:
            ev = mask_evidence(means[idx], views, seed=k)
            if ev.samples >= 20 and ev.covered < min_mask_coverage:
                object_ids[idx] = -1
                continue
            votes = ev.labels
        T, size = object_frame(means[idx], opacities[idx])
        label = next(iter(votes), "") if votes and next(iter(votes.values())) > 0.2 else ""
        objects.append(SceneObject(k, "", label, idx, T, size, votes))
    names: Counter[str] = Counter()
    for o in objects:
        base = (o.label or "object").replace(" ", "_")
        names[base] += 1
        o.name = base if names[base] == 1 else f"{base}_{names[base]}"
    # a label used twice gets numbered names on both, so neither reads as the only one
    for o in objects:
        base = (o.label or "object").replace(" ", "_")
        if names[base] > 1 and o.name == base:
            o.name = f"{base}_1"
    return objects
