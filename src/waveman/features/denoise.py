"""Density-based noise suppression (paper Section IV-B, "Noise Suppression", ref. DBSCAN).

Two backends give DBSCAN labels for an (N, 3) cloud in metres:

- ``"sklearn"``: :class:`sklearn.cluster.DBSCAN`, exact. It costs about 1 ms per call whatever
  the cloud size (input validation and tree construction), which alone is the whole per-instance
  budget, so it is the reference, not the default.
- ``"grid"``: DBSCAN on a voxel grid of cell size ``eps`` (the classic grid approximation):
  a point's density is the number of points in its cell and the 26 cells around it; a cell is
  *core* when that density reaches ``min_samples``; adjacent core cells join one cluster (connected
  components over the 26-neighbourhood, by label propagation); points of a non-core cell next to a core cell are the
  cluster's border points, the rest are noise (-1). Neighbourhoods are cubes of side 3 eps
  rather than balls of radius eps, so densities are higher than exact DBSCAN's; tests check that
  the dominant cluster agrees with scikit-learn's. About 0.1 ms for 1000 points.
"""

from __future__ import annotations

import numpy as np
from sklearn.cluster import DBSCAN

#: Bounding boxes up to this many cells use a dense lookup table (1 MB of int64).
_MAX_LOOKUP_CELLS = 131_072
_OFFSETS = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)], np.int64)


def dbscan_labels(xyz: np.ndarray, eps_m: float, min_samples: int, backend: str = "grid") -> np.ndarray:
    """DBSCAN cluster label of every point (int64, -1 = noise)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"dbscan_labels: expected (N, 3) coordinates, got shape {xyz.shape}")
    if not np.isfinite(xyz).all():
        raise ValueError("dbscan_labels: coordinates must be finite")
    if not eps_m > 0:
        raise ValueError(f"dbscan_labels: eps_m must be positive, got {eps_m}")
    if len(xyz) == 0:
        return np.zeros(0, np.int64)
    if backend == "sklearn":
        return DBSCAN(eps=eps_m, min_samples=min_samples).fit_predict(xyz).astype(np.int64)
    if backend != "grid":
        raise ValueError(f"dbscan_labels: backend {backend!r} is not one of grid, sklearn")
    return _grid_dbscan(xyz, eps_m, min_samples)


def _grid_dbscan(xyz: np.ndarray, eps_m: float, min_samples: int) -> np.ndarray:
    cell = np.floor(xyz * (1.0 / eps_m)).astype(np.int64)
    cell -= cell.min(axis=0) - 1          # a margin of one empty cell on every side
    dims = cell.max(axis=0) + 2
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    # np.unique without its overhead: sort once, mark the starts of runs.
    order = np.argsort(key, kind="stable")
    sk = key[order]
    start = np.empty(sk.size, bool)
    start[0] = True
    np.not_equal(sk[1:], sk[:-1], out=start[1:])
    cells = sk[start]
    m = cells.size
    run = np.cumsum(start) - 1
    inv = np.empty_like(run)
    inv[order] = run
    count = np.bincount(run, minlength=m)
    neighbours = cells[:, None] + (_OFFSETS[:, 0] * dims[1] + _OFFSETS[:, 1]) * dims[2] + _OFFSETS[:, 2]
    volume = int(np.prod(dims))
    if volume <= _MAX_LOOKUP_CELLS:  # a dense cell -> index table beats 27 binary searches per cell
        lookup = np.full(volume, -1, np.int64)
        lookup[cells] = np.arange(m)
        pos = lookup[neighbours]     # the one-cell margin keeps every neighbour inside the box
        hit = pos >= 0
        pos[~hit] = 0
    else:
        pos = np.searchsorted(cells, neighbours)
        pos[pos >= m] = 0
        hit = cells[pos] == neighbours
    density = np.where(hit, count[pos], 0).sum(axis=1)
    core = density >= min_samples
    if not core.any():
        return np.full(len(xyz), -1, np.int64)
    # Clusters = connected components of core cells under 26-adjacency: propagate the smallest
    # cell index through links, with pointer jumping (label = label[label]) so the number of
    # rounds grows with the log of the cluster's diameter. Plain numpy: scipy.sparse's
    # constructors cost more than this whole loop at these sizes.
    link = hit & core[pos] & core[:, None]
    self_idx = np.arange(m)
    nb = np.where(link, pos, self_idx[:, None])
    label = self_idx.copy()
    while True:
        new = np.minimum(label, label[nb].min(axis=1))
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    label = np.where(core, label, m)
    # Border cells take the label of an adjacent core cell (the smallest, like DBSCAN's first come).
    border = ~core & (hit & core[pos]).any(axis=1)
    if border.any():
        cand = np.where(hit[border] & core[pos[border]], label[pos[border]], m)
        label[border] = cand.min(axis=1)
    label = np.where(label < m, label, -1)
    # Dense 0..K-1 numbering (components of non-core cells leave gaps).
    roots = np.unique(label[label >= 0])
    remap = np.full(m + 1, -1, np.int64)
    remap[roots] = np.arange(roots.size)
    return remap[label][inv]


def dominant_cluster(xyz: np.ndarray, eps_m: float, min_samples: int, backend: str = "grid",
                     weights: np.ndarray | None = None) -> np.ndarray:
    """Bool mask of the points of the DBSCAN cluster with the largest total weight (all False if
    DBSCAN finds no cluster)."""
    labels = dbscan_labels(xyz, eps_m, min_samples, backend)
    keep = labels >= 0
    if not keep.any():
        return keep
    w = np.ones(len(labels)) if weights is None else np.asarray(weights, np.float64)
    mass = np.bincount(labels[keep], weights=w[keep])
    return labels == int(np.argmax(mass))
