"""Navigable surfaces of a house for a cylinder body, and geodesic distances over them.

A column of voxels can hold several walking surfaces (a floor under a floor, a stair step),
so the grid has layers: node (l, x, z) is the l-th surface from the bottom in column (x, z).
A node is navigable where the body fits (nothing between the climb height and the body
height within its radius) and it belongs to the largest connected island, like Habitat's
navmesh with its island filtering. Moves go to the 16 nearest columns (8 neighbours and the
knight moves, which cut the 8-neighbour metric's error from 8% to under 3%). An edge is as long
as the move across the floor (house generator v1) or, from v2 on, as the 3-D move with its
change of height, as Habitat measures paths on its navmesh (a flight counts its rise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from pirlnav.config import SimConfig
from pirlnav.sim.house import House

MAX_LAYERS = 4

# (dx, dz, intermediate columns that must be walkable too)
MOVES = [(dx, dz, ()) for dx in (-1, 0, 1) for dz in (-1, 0, 1) if dx or dz] + [
    (sx * a, sz * b, ((0, sz * 1) if a == 1 else (sx * 1, 0), (sx * 1, sz * 1)))
    for a, b in ((1, 2), (2, 1))
    for sx in (-1, 1)
    for sz in (-1, 1)
]


@dataclass(frozen=True, eq=False)
class NavGrid:
    """Walking surfaces and the navigation graph of one house."""

    origin: np.ndarray
    """float64[3]: world position of voxel (0, 0, 0)'s min corner (the house's)."""
    voxel_size: float
    """Column width in metres."""
    height: np.ndarray
    """int32[L, X, Z]: voxel y of each node's walking plane, -1 where there is no surface."""
    navigable: np.ndarray
    """bool[L, X, Z]: the body fits here and the node is on the main island."""
    graph: sparse.csr_matrix
    """Edge lengths in metres between node ids (l * X + x) * Z + z of navigable nodes."""
    climb: int
    """Largest height step between neighbouring nodes, in voxels."""
    vertical: bool = False
    """Edges and paths count the change of height (3-D lengths, from house generator v2)."""

    @property
    def shape(self) -> tuple[int, int, int]:
        """(L, X, Z)."""
        return tuple(self.height.shape)  # type: ignore[return-value]

    def node_positions(self, nodes: np.ndarray) -> np.ndarray:
        """World positions (n, 3) of node ids (n,): column centre, on the walking plane."""
        L, X, Z = self.shape
        layer, rest = np.divmod(np.asarray(nodes), X * Z)
        x, z = np.divmod(rest, Z)
        y = self.height[layer, x, z]
        vs = self.voxel_size
        return self.origin + np.stack([(x + 0.5) * vs, y * vs, (z + 0.5) * vs], axis=-1)

    def nodes_at(self, positions: np.ndarray) -> np.ndarray:
        """Navigable node ids (n,) under world positions (n, 3), -1 where there is none."""
        L, X, Z = self.shape
        p = (np.asarray(positions, np.float64) - self.origin) / self.voxel_size
        x = np.floor(p[:, 0]).astype(np.int64)
        z = np.floor(p[:, 2]).astype(np.int64)
        inside = (x >= 0) & (x < X) & (z >= 0) & (z < Z)
        x, z = np.clip(x, 0, X - 1), np.clip(z, 0, Z - 1)
        h = self.height[:, x, z].astype(np.float64)  # (L, n)
        gap = np.abs(h - p[:, 1])
        gap[~self.navigable[:, x, z]] = np.inf
        best = np.argmin(gap, axis=0)
        ok = inside & (gap[best, np.arange(len(x))] <= self.climb)
        return np.where(ok, (best * X + x) * Z + z, -1)

    def distances_from(self, sources: np.ndarray) -> np.ndarray:
        """Geodesic distance in metres from the nearest of `sources` to every node (inf off it)."""
        sources = np.unique(np.asarray(sources, np.int64))
        if len(sources) == 0:
            return np.full(self.graph.shape[0], np.inf, np.float32)
        dist = csgraph.dijkstra(self.graph, directed=False, indices=sources, min_only=True)
        return dist.astype(np.float32)


def _body_disc(radius_vox: float) -> np.ndarray:
    """Columns a body at a column centre overlaps: those whose nearest point is within radius."""
    n = int(np.ceil(radius_vox + 0.5))
    a = np.arange(-n, n + 1)
    near = np.maximum(np.abs(a) - 0.5, 0.0)
    return near[:, None] ** 2 + near[None, :] ** 2 < radius_vox**2


def walking_surfaces(
    occupied: np.ndarray, voxel_size: float, radius: float, body: float, climb: float
) -> np.ndarray:
    """Boolean (X, Y, Z): voxel layer y is a walking plane the body fits on (y-1 solid)."""
    X, Y, Z = occupied.shape
    body_v = int(np.ceil(body / voxel_size - 1e-6))
    climb_v = int(round(climb / voxel_size))
    pad = np.concatenate([occupied, np.ones((X, body_v + 1, Z), bool)], axis=1)
    count = np.concatenate(
        [np.zeros((X, 1, Z), np.int32), np.cumsum(pad, axis=1, dtype=np.int32)], 1
    )
    y = np.arange(Y)
    solid_below = np.zeros_like(occupied)
    solid_below[:, 1:, :] = occupied[:, :-1, :]
    headroom = (count[:, y + body_v, :] - count[:, y, :]) == 0
    blocked = (count[:, y + body_v, :] - count[:, y + climb_v, :]) > 0
    disc = _body_disc(radius / voxel_size)
    blocked = ndimage.binary_dilation(blocked, structure=disc[:, None, :])
    return solid_below & headroom & ~blocked


def counts_height(house: House) -> bool:
    """Whether a house's paths are measured in 3-D, height included (generator v2 on)."""
    return house.version >= 2


def build_navgrid(
    house: House,
    radius: float = SimConfig.agent_radius,
    body: float = SimConfig.agent_height,
    climb: float = SimConfig.max_climb,
) -> NavGrid:
    """The navigation grid of a house for a cylinder body (Habitat's, by default)."""
    vs = house.voxel_size
    surf = walking_surfaces(house.material > 0, vs, radius, body, climb)
    X, Y, Z = surf.shape
    rank = np.cumsum(surf, axis=1) - 1
    xs, ys, zs = np.nonzero(surf)
    ls = rank[xs, ys, zs]
    keep = ls < MAX_LAYERS
    L = int(min(max(ls.max(initial=0) + 1, 1), MAX_LAYERS))
    height = -np.ones((L, X, Z), np.int32)
    height[ls[keep], xs[keep], zs[keep]] = ys[keep]
    climb_v = int(round(climb / vs))
    vertical = counts_height(house)
    graph = _build_graph(height, climb_v, vs, vertical)
    n_comp, labels = csgraph.connected_components(graph, directed=False)
    exists = (height >= 0).ravel()
    sizes = np.bincount(labels[exists], minlength=n_comp)
    main = labels == int(np.argmax(sizes))
    navigable = (main & exists).reshape(L, X, Z)
    graph = _build_graph(np.where(navigable, height, -1), climb_v, vs, vertical)
    return NavGrid(house.origin.copy(), vs, height, navigable, graph, climb_v, vertical)


def _shifted(height: np.ndarray, dx: int, dz: int) -> np.ndarray:
    """height[:, x + dx, z + dz] aligned to (x, z), -1 outside the grid."""
    L, X, Z = height.shape
    out = -np.ones_like(height)
    xs = slice(max(0, -dx), min(X, X - dx))
    zs = slice(max(0, -dz), min(Z, Z - dz))
    out[:, xs, zs] = height[:, xs.start + dx : xs.stop + dx, zs.start + dz : zs.stop + dz]
    return out


def _build_graph(
    height: np.ndarray, climb: int, vs: float, vertical: bool = False
) -> sparse.csr_matrix:
    """Undirected edges between existing nodes of compatible height (see _MOVES); with
    `vertical`, each as long as its 3-D move (the height change included)."""
    L, X, Z = height.shape
    ids = np.arange(L * X * Z).reshape(L, X, Z)
    exists = height >= 0
    rows, cols, vals = [], [], []

    def near(h: np.ndarray, dx: int, dz: int) -> np.ndarray:
        """(L, X, Z): some layer of column (x+dx, z+dz) is within climb of h."""
        other = _shifted(height, dx, dz)  # (L', X, Z)
        ok = (other[None] >= 0) & (np.abs(other[None] - h[:, None]) <= climb)
        return ok.any(axis=1)

    for dx, dz, between in MOVES:
        if (dx, dz) < (0, 0):
            continue  # each undirected edge once
        other = _shifted(height, dx, dz)
        ok_between = exists.copy()
        for bx, bz in between:
            ok_between &= near(height, bx, bz)
        length = vs * float(np.hypot(dx, dz))
        for l2 in range(L):
            ok = ok_between & (other[l2][None] >= 0) & (np.abs(other[l2][None] - height) <= climb)
            l1, x, z = np.nonzero(ok)
            rows.append(ids[l1, x, z])
            cols.append(ids[l2, x + dx, z + dz])
            if vertical:
                rise = vs * (other[l2, x, z] - height[l1, x, z]).astype(np.float64)
                vals.append(np.hypot(length, rise))
            else:
                vals.append(np.full(len(x), length))
    rows_a, cols_a, vals_a = (np.concatenate(a) for a in (rows, cols, vals))
    n = L * X * Z
    g = sparse.coo_matrix((vals_a, (rows_a, cols_a)), shape=(n, n)).tocsr()
    return (g + g.T).tocsr()
