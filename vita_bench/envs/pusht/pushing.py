"""Quasi-static pushing model of the PushT block, the expert's planning substrate.

With ``space.damping = 0`` the block keeps no velocity between physics steps and the agent/block
contact is frictionless, so a push is an impulse along the contact normal: with the contact fixed
in the block's frame the block turns about a fixed centre of rotation, by an amount proportional
to the pusher's travel along the normal. Everything here works in the block's body frame, so it is
computed once and reused for every pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vita_bench.envs.pusht.geometry import AGENT_RADIUS, CENTER_OF_GRAVITY, TEE_OUTLINE

COG = np.array(CENTER_OF_GRAVITY)
CLEARANCE = AGENT_RADIUS + 8.0
"""Distance kept between the agent's centre and the block while travelling around it."""
_EDGE_A = TEE_OUTLINE
_EDGE_B = np.roll(TEE_OUTLINE, -1, axis=0)
_CONVEX = (0, 1, 2, 4, 5, 7)
"""Outline vertices where the T is convex (3 and 6 are the inner corners)."""
SIDE_GAP = 2.0
"""Gap kept between the disc and the faces it is not pushing (no jamming in the inner corners)."""


def perp(v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``(..., 2)`` by +90 degrees."""
    return np.stack((-v[..., 1], v[..., 0]), axis=-1)


def edge_outward_normals() -> np.ndarray:
    t = _EDGE_B - _EDGE_A
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return np.stack((t[:, 1], -t[:, 0]), axis=1)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances from points ``(..., 2)`` to segments ``a``-``b`` (broadcast)."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def edge_distances(points: np.ndarray) -> np.ndarray:
    """``(N, 8)`` distances from body-frame points to each edge of the T outline."""
    return point_segment_distance(points[:, None, :], _EDGE_A[None], _EDGE_B[None])


def segment_clearance(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Exact distance from segments ``p``-``q`` (``(N, 2)`` each) to the T's outline: the
    nearest of the end-point/segment distances, zero where a segment crosses an edge."""
    p, q = p[:, None, :], q[:, None, :]
    a, b = _EDGE_A[None], _EDGE_B[None]
    d = np.minimum.reduce(
        [
            point_segment_distance(p, a, b),
            point_segment_distance(q, a, b),
            point_segment_distance(a, p, q),
            point_segment_distance(b, p, q),
        ]
    )
    crosses = (_side(p, q, a) * _side(p, q, b) < 0) & (_side(a, b, p) * _side(a, b, q) < 0)
    return np.where(crosses, 0.0, d).min(axis=1)


def _side(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of the turn a -> b -> c (cross product)."""
    ab, ac = b - a, c - a
    return ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0]


@dataclass(frozen=True)
class Contacts:
    """Candidate pushes, in the block frame: where the agent touches and along which normal."""

    point: np.ndarray  # (K, 2) contact point on the outline
    normal: np.ndarray  # (K, 2) unit normal pointing into the block (the impulse direction)
    lever: np.ndarray  # (K,) moment arm (point - cog) x normal
    group: np.ndarray  # (K,) edge id 0..7, or 8 + vertex id for contacts around a corner
    pusher: np.ndarray  # (K, 2) agent centre when touching
    approach: np.ndarray  # (K, 2) where the agent arrives before moving straight in

    def __len__(self) -> int:
        return len(self.point)


def build_contacts(spacing: float = 3.0, corner_steps: int = 0) -> Contacts:
    """Face points every ``spacing`` px (and optionally a fan of ``corner_steps`` normals around
    each convex corner), keeping those where the disc fits without touching another face and
    can be reached straight in.

    Corners are off by default: a frictionless disc pushing a corner slides off it to one side,
    so the modelled push is not the one that happens (faces track the model to ~1 %).
    """
    outward = edge_outward_normals()
    points, normals, groups = [], [], []
    for e in range(len(_EDGE_A)):
        length = float(np.linalg.norm(_EDGE_B[e] - _EDGE_A[e]))
        for s in np.linspace(0.0, 1.0, max(2, round(length / spacing) + 1)):
            points.append(_EDGE_A[e] + s * (_EDGE_B[e] - _EDGE_A[e]))
            normals.append(outward[e])
            groups.append(e)
    for v in _CONVEX:
        n_in, n_out = outward[v - 1], outward[v]  # edges arriving at and leaving vertex v
        a0 = math.atan2(n_in[1], n_in[0])
        turn = math.remainder(math.atan2(n_out[1], n_out[0]) - a0, 2 * math.pi)
        for k in range(1, corner_steps + 1):
            a = a0 + turn * k / (corner_steps + 1)
            points.append(TEE_OUTLINE[v])
            normals.append((math.cos(a), math.sin(a)))
            groups.append(8 + v)
    point, out, group = np.array(points), np.array(normals), np.array(groups)
    pusher = point + AGENT_RADIUS * out
    dist = edge_distances(pusher)
    touched = _touched_edges(group)
    keep = (dist >= np.where(touched, AGENT_RADIUS - 1e-6, AGENT_RADIUS + SIDE_GAP)).all(axis=1)
    approach = np.full_like(point, np.nan)
    for k in np.flatnonzero(keep):
        approach[k] = _approach_point(point[k], out[k])
    keep &= ~np.isnan(approach[:, 0])
    point, out, pusher, approach = point[keep], out[keep], pusher[keep], approach[keep]
    normal = -out
    r = point - COG
    lever = r[:, 0] * normal[:, 1] - r[:, 1] * normal[:, 0]
    return Contacts(point, normal, lever, group[keep], pusher, approach)


def _touched_edges(group: np.ndarray) -> np.ndarray:
    """``(K, 8)``: the edges a contact may touch (its face, or both faces of its corner)."""
    n = len(_EDGE_A)
    touched = np.zeros((len(group), n), bool)
    face = group < n
    touched[np.flatnonzero(face), group[face]] = True
    corner = np.flatnonzero(~face)
    v = group[corner] - n
    touched[corner, v] = True
    touched[corner, (v - 1) % n] = True
    return touched


def _approach_point(point: np.ndarray, out: np.ndarray) -> np.ndarray:
    """First point along the outward normal with travel clearance; the way in from it must stay
    clear of every face but the one pushed (NaN when there is none, e.g. deep in a corner)."""
    touch = point + AGENT_RADIUS * out
    for extra in (12.0, 20.0, 30.0, 45.0, 60.0, 80.0):
        far = point + (AGENT_RADIUS + extra) * out
        if edge_distances(far[None]).min() < CLEARANCE:
            continue
        way = touch[None] + np.linspace(0.05, 1.0, 16)[:, None] * (far - touch)[None]
        if edge_distances(way).min() >= AGENT_RADIUS - 1e-6:
            return far
    return np.full(2, np.nan)


def push_motion(normal: np.ndarray, lever: np.ndarray, travel: np.ndarray, inertia: float):
    """CoG displacement (block frame at push start, ``(..., 2)``) and rotation of a push.

    ``travel`` is the agent's travel along the normal; an impulse ``lam`` along the normal moves
    the contact point by ``lam * (1 + lever**2 / I)`` (unit mass), turns the block by
    ``lam * lever / I`` and, integrated at constant body-frame twist, moves the CoG along an arc.
    """
    lam = travel / (1.0 + lever**2 / inertia)
    phi = lam * lever / inertia
    half = 0.5 * phi
    sinc = np.sinc(phi / np.pi)  # sin(phi) / phi
    cosc = half * np.sinc(half / np.pi) ** 2  # (1 - cos(phi)) / phi
    disp = lam[..., None] * (sinc[..., None] * normal + cosc[..., None] * perp(normal))
    return disp, phi


class RouteGraph:
    """Way-points around the T (block frame) and their all-pairs shortest paths.

    Nodes sit at ``CLEARANCE`` from the outline: fans around the convex corners and one point in
    each inner corner. Travel around the block follows them so the agent never brushes it. Near a
    wall some nodes are off the workspace; callers then pass the nodes pulled back onto it, and
    the graph is rebuilt for them with a smaller clearance.
    """

    def __init__(self):
        outward = edge_outward_normals()
        nodes = []
        for v in range(len(TEE_OUTLINE)):
            n_in, n_out = outward[v - 1], outward[v]
            if v in _CONVEX:
                a0 = math.atan2(n_in[1], n_in[0])
                turn = math.remainder(math.atan2(n_out[1], n_out[0]) - a0, 2 * math.pi)
                for k in range(4):
                    a = a0 + turn * k / 3
                    # 1/cos(half step) keeps the chords between fan nodes at CLEARANCE.
                    radius = CLEARANCE / math.cos(turn / 6) + 1.0
                    nodes.append(TEE_OUTLINE[v] + radius * np.array((math.cos(a), math.sin(a))))
            else:
                bisector = n_in + n_out
                nodes.append(TEE_OUTLINE[v] + (CLEARANCE + 1.0) * bisector)
        self.nodes = np.array(nodes)
        self._edge = self._edges(self.nodes, CLEARANCE - 2.0)
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    @staticmethod
    def _edges(nodes: np.ndarray, clearance: float) -> np.ndarray:
        n = len(nodes)
        i, j = np.triu_indices(n, 1)
        clear = segment_clearance(nodes[i], nodes[j]) >= clearance
        edge = np.full((n, n), np.inf)
        length = np.linalg.norm(nodes[i] - nodes[j], axis=1)
        edge[i[clear], j[clear]] = edge[j[clear], i[clear]] = length[clear]
        np.fill_diagonal(edge, 0.0)
        return edge

    def shortest(self, usable: np.ndarray, nodes: np.ndarray | None = None, clearance=None):
        """All-pairs distances and next hops over the usable nodes (Floyd-Warshall); cached for
        the standard nodes, rebuilt for moved ones."""
        if nodes is not None:
            return _floyd_warshall(self._edges(nodes, clearance), usable)
        key = usable.tobytes()
        if key not in self._cache:
            if len(self._cache) > 256:  # masks only vary near the walls; keep memory bounded
                self._cache.clear()
            self._cache[key] = _floyd_warshall(self._edge, usable)
        return self._cache[key]

    def visible(self, points: np.ndarray, nodes=None, clearance=CLEARANCE - 2.0) -> np.ndarray:
        """``(N, nodes)``: whether the straight way from each point to each node is clear."""
        nodes = self.nodes if nodes is None else nodes
        n = len(nodes)
        p = np.repeat(points, n, axis=0)
        q = np.tile(nodes, (len(points), 1))
        return (segment_clearance(p, q) >= clearance).reshape(len(points), n)


def _floyd_warshall(edge: np.ndarray, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dist = np.where(usable[:, None] & usable[None, :], edge, np.inf)
    n = len(dist)
    nxt = np.tile(np.arange(n), (n, 1))
    for k in range(n):
        via = dist[:, k : k + 1] + dist[k : k + 1, :]
        better = via < dist
        dist = np.where(better, via, dist)
        nxt = np.where(better, nxt[:, k : k + 1], nxt)
    return dist, nxt
