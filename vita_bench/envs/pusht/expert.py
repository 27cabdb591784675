"""Scripted PushT expert: plan a push with the quasi-static model, walk around the block to the
chosen contact, push while steering, repeat.

A decision scores every (contact, push length) by the cost of a plan of at most two pushes: walk to
the contact, push, then either stop (cost: the remaining pose error) or walk to a contact whose
push ends exactly at the goal and do that push (a pre-computed set of "final pushes"). The agent
follows way-points around the block (never brushing it), moves straight in, and pushes along the
modelled arc, re-optimising every step the contact point on the same face (sliding is free without
friction) and the remaining length. Everything is a deterministic function of the state; ``rng``
only scales the agent's speed a little from episode to episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import gymnasium as gym
import numpy as np
from scipy.spatial import cKDTree

from vita_bench.envs.expert import Expert
from vita_bench.envs.pusht.env import BLOCK_MOMENT
from vita_bench.envs.pusht.geometry import (
    AGENT_RADIUS,
    GOAL_POSE,
    TEE_OUTLINE,
    WALL_INNER,
    WORKSPACE,
    rotation,
    wrap_angle,
)
from vita_bench.envs.pusht.pushing import (
    CLEARANCE,
    COG,
    Contacts,
    RouteGraph,
    build_contacts,
    edge_distances,
    push_motion,
    segment_clearance,
)

# Costs, in px of pose error (the error weighs 1/45 rad like 1 px: about equal coverage loss).
ANGLE_SCALE = 45.0
ERROR_COST = 3.0
TRAVEL_COST = 0.03
PUSH_COST = 0.01
SLIDE_COST = 0.05
STOP_MARGIN = 0.05
"""Stopping a push must beat pushing on by this much (on the planned arc both cost the same)."""
TIE = 0.3
"""Push lengths this close to the best count as equally good; the longest is taken."""
NEIGHBOURS = 6
FINAL_RADIUS = 20.0
"""Poses farther than this from the final-push set are not costed by it (search speed)."""
PUSH_GRID = np.concatenate(([0.0], np.arange(0.5, 3.0, 0.5), np.arange(3.0, 12.0, 1.5),
                            np.arange(12.0, 241.0, 6.0)))  # fmt: skip
FINAL_GRID = np.arange(1.0, 221.0, 1.0)

# Motion.
MAX_STEP = 20.0
"""Largest move of the commanded target between two steps (px): a cursor, not a teleport."""
ROUTE_LEAD = 30.0
PUSH_LEAD = 18.0
ARRIVED = 3.0
STALL_STEPS = 8
BLOCKED_STEPS = 30
BOUNDS = (2.0, WORKSPACE - 2.0)
_REACH = float(np.linalg.norm(TEE_OUTLINE - COG, axis=1).max())
"""Farthest outline point from the centre of gravity."""


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Tables:
    """Pose-independent planning tables (block frame), built once per process."""

    contacts: Contacts
    graph: RouteGraph
    node_to_approach: np.ndarray  # (nodes, K) straight way from a node to an approach point
    switch: np.ndarray  # (K, K) travel from touching contact i to touching contact j
    disp: np.ndarray  # (K, D) x 2: CoG displacement of each grid push
    phi: np.ndarray  # (K, D) rotation of each grid push
    final_tree: cKDTree  # poses one push away from the goal, in error coordinates
    final_contact: np.ndarray  # the contact of each of those pushes
    final_length: np.ndarray  # and its length


@lru_cache(maxsize=1)
def planning_tables() -> Tables:
    contacts = build_contacts()
    graph = RouteGraph()
    seen = graph.visible(contacts.approach).T
    gap = np.linalg.norm(graph.nodes[:, None] - contacts.approach[None], axis=-1)
    node_to_approach = np.where(seen, gap, np.inf)
    lengths = np.broadcast_to(PUSH_GRID, (len(contacts), len(PUSH_GRID)))
    disp, phi = push_motion(
        contacts.normal[:, None], contacts.lever[:, None], lengths, BLOCK_MOMENT
    )
    tree, final_contact, final_length = _final_pushes(contacts)
    switch = _switch_travel(contacts, graph, node_to_approach)
    return Tables(
        contacts, graph, node_to_approach, switch, disp, phi, tree, final_contact, final_length
    )


def _goal_cog() -> np.ndarray:
    return np.array(GOAL_POSE[:2]) + rotation(GOAL_POSE[2]) @ COG


def _error_coords(cog: np.ndarray, angle) -> np.ndarray:
    """``(..., 3)`` pose coordinates ``(cog_x, cog_y, ANGLE_SCALE * angle error)``."""
    err = ANGLE_SCALE * wrap_angle(np.asarray(angle) - GOAL_POSE[2])
    return np.concatenate((cog, err[..., None]), axis=-1)


def _final_pushes(contacts: Contacts):
    """Poses from which one push (contact, length) ends exactly at the goal: the goal pulled
    backwards along every push arc."""
    k = len(contacts)
    back = -np.broadcast_to(FINAL_GRID, (k, len(FINAL_GRID)))
    disp, phi = push_motion(contacts.normal[:, None], contacts.lever[:, None], back, BLOCK_MOMENT)
    cog = _goal_cog() + disp @ rotation(GOAL_POSE[2]).T
    z = _error_coords(cog, GOAL_POSE[2] + phi).reshape(-1, 3)
    return cKDTree(z), np.repeat(np.arange(k), len(FINAL_GRID)), np.tile(FINAL_GRID, k)


def _switch_travel(contacts: Contacts, graph: RouteGraph, node_to_approach) -> np.ndarray:
    """Travel from touching contact i to touching contact j: slide along a shared face, or back
    out, go around on the way-points (or straight when clear) and move in."""
    dist, _ = graph.shortest(np.ones(len(graph.nodes), bool))
    start = (node_to_approach.T[:, :, None] + dist[None]).min(axis=1)  # (K, nodes)
    around = (start[:, :, None] + node_to_approach[None]).min(axis=1)  # (K, K)
    a = contacts.approach
    i, j = np.triu_indices(len(a), 1)
    clear = segment_clearance(a[i], a[j]) >= CLEARANCE - 2.0
    direct = np.full((len(a), len(a)), np.inf)
    length = np.linalg.norm(a[i] - a[j], axis=1)
    direct[i[clear], j[clear]] = direct[j[clear], i[clear]] = length[clear]
    np.fill_diagonal(direct, 0.0)
    way_in = np.linalg.norm(contacts.pusher - a, axis=1)
    travel = way_in[:, None] + np.minimum(direct, around) + way_in[None, :]
    same = contacts.group[:, None] == contacts.group[None, :]
    slide = np.linalg.norm(contacts.pusher[:, None] - contacts.pusher[None], axis=-1)
    return np.where(same, np.minimum(slide, travel), travel)


def _inside_walls(cog: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Whether the block at each pose stays inside the walls (touching is fine)."""
    lo, hi = WALL_INNER[0] - 1.0, WALL_INNER[1] + 1.0
    safe = np.all((cog > lo + _REACH) & (cog < hi - _REACH), axis=-1)
    if safe.all():
        return safe
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    local = TEE_OUTLINE - COG
    x = cog[..., 0:1] + c * local[:, 0] - s * local[:, 1]
    y = cog[..., 1:2] + s * local[:, 0] + c * local[:, 1]
    return (x.min(-1) > lo) & (x.max(-1) < hi) & (y.min(-1) > lo) & (y.max(-1) < hi)


def _on_workspace(points: np.ndarray) -> np.ndarray:
    return np.all((points >= BOUNDS[0]) & (points <= BOUNDS[1]), axis=-1)


@dataclass(frozen=True)
class _Ways:
    """The way-point graph (block frame) usable at one block pose."""

    nodes: np.ndarray
    usable: np.ndarray
    dist: np.ndarray
    nxt: np.ndarray
    to_approach: np.ndarray  # (nodes, K)
    clearance: float

    @property
    def standard(self) -> bool:
        return bool(self.usable.all()) and self.clearance == CLEARANCE - 2.0


class _Routes:
    """Shortest ways from one start point: to every contact (straight when clear, else over
    the way-points) and, as a fallback, toward the open workspace."""

    def __init__(self, expert: PushTExpert, start: np.ndarray, ways: _Ways):
        c = expert.contacts
        self.contacts, self.start, self.ways = c, start, ways
        graph = expert.tables.graph
        seen = graph.visible(start[None], ways.nodes, ways.clearance)[0] & ways.usable
        self.to_node = np.where(seen, np.linalg.norm(ways.nodes - start, axis=1), np.inf)
        self.via = (self.to_node[:, None] + ways.dist).min(axis=0)  # start -> each node
        via_app = self.via[:, None] + np.where(ways.usable[:, None], ways.to_approach, np.inf)
        self.last = np.argmin(via_app, axis=0)
        self.around = via_app[self.last, np.arange(len(c))]
        clear = segment_clearance(np.broadcast_to(start, c.approach.shape), c.approach)
        straight = np.linalg.norm(c.approach - start, axis=1)
        self.direct = np.where(clear >= ways.clearance, straight, np.inf)
        way_in = np.linalg.norm(c.pusher - c.approach, axis=1)
        self.travel = np.minimum(self.direct, self.around) + way_in

    def _to_node(self, end: int) -> list:
        node = int(np.argmin(self.to_node + self.ways.dist[:, end]))
        points = [self.ways.nodes[node]]
        while node != end:
            node = int(self.ways.nxt[node, end])
            points.append(self.ways.nodes[node])
        return points

    def to_contact(self, k: int) -> list:
        c = self.contacts
        middle = self._to_node(int(self.last[k])) if self.around[k] < self.direct[k] else []
        return [self.start, *middle, c.approach[k], c.pusher[k]]

    def to_open(self, origin: np.ndarray, rot: np.ndarray) -> list:
        """To the reachable way-point nearest the workspace centre (or just back off)."""
        centre = (np.full(2, WORKSPACE / 2) - origin) @ rot
        gap = np.linalg.norm(self.ways.nodes - centre, axis=1)
        gap = np.where(np.isfinite(self.via), gap, np.inf)
        if not np.isfinite(gap.min()):
            return [self.start]
        return [self.start, *self._to_node(int(np.argmin(gap)))]


# --------------------------------------------------------------------------- expert


class PushTExpert(Expert):
    """Solves PushT from privileged state (block pose, agent position).

    Modes: ``plan`` (choose the next push), ``move`` (walk the way-points to its contact) and
    ``push``. The commanded target moves at most ``MAX_STEP`` px per step.
    """

    def __init__(self, env: gym.Env, rng: np.random.Generator):
        super().__init__(env, rng)
        self.tables = planning_tables()
        self.contacts = self.tables.contacts
        self._goal_z = _error_coords(_goal_cog(), GOAL_POSE[2])
        self.reset(None, None)

    def reset(self, obs: dict | None, info: dict | None) -> None:
        self.mode = "plan"
        self.contact: int | None = None  # the contact approached or pushed
        self.touching: int | None = None  # the contact the agent pushed at last
        self.path: np.ndarray | None = None  # block-frame way-points
        self.target: np.ndarray | None = None
        self.speed = float(self.rng.uniform(0.9, 1.1))
        self._step = 0
        self._blocked = np.full(len(self.contacts), -1)  # step until which a contact is avoided
        self._usable = np.ones(len(self.contacts), bool)
        self._progress, self._stalled, self._pushed = 0.0, 0, 0

    def act(self, obs: dict, info: dict) -> np.ndarray:
        ax, ay, _, _ = self.env.agent_state()
        agent = np.array((ax, ay))
        if self.target is None:
            self.target = agent.copy()
        x, y, angle = self.env.block_pose()
        origin, rot = np.array((x, y)), rotation(angle)
        self._step += 1
        self._usable = self._reachable(origin, rot)
        desired = None
        for _ in range(3):  # a finished phase hands over to the next one within the same step
            if self.mode == "plan":
                self._plan(agent, origin, angle, rot)
            if self.mode == "move":
                desired = self._follow_route(agent, origin, rot)
            elif self.mode == "push":
                desired = self._push(origin, angle, rot)
            if desired is not None:
                break
        return self._limit(agent if desired is None else desired)

    def _reachable(self, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Contacts whose touch and approach points are on the workspace and not blocked."""
        c = self.contacts
        inside = _on_workspace(origin + np.concatenate((c.pusher, c.approach)) @ rot.T)
        return inside[: len(c)] & inside[len(c) :] & (self._blocked < self._step)

    def _limit(self, desired: np.ndarray) -> np.ndarray:
        step = desired - self.target
        norm = float(np.hypot(*step))
        if norm > MAX_STEP:
            step *= MAX_STEP / norm
        self.target = np.clip(self.target + step, 0.0, WORKSPACE)
        return self.target.astype(np.float32)

    # ---------------------------------------------------------------- plan

    def _plan(self, agent, origin, angle, rot) -> None:
        """Choose the contact and set up the route to it (the push length is re-chosen while
        pushing)."""
        agent_b = (agent - origin) @ rot
        travel, route, routes = self._travel(agent_b, origin, rot)
        cog = origin + rot @ COG
        final_k, final_cost = self._best_final_push(cog, angle, travel)
        cost = self._push_costs(cog, angle, rot, travel=travel, bound=final_cost)
        # Only pushes that beat not pushing at that contact (as the push step will judge them).
        useless = cost[:, 1:] >= cost[:, :1] - STOP_MARGIN
        total = np.where(useless, np.inf, cost[:, 1:] + TRAVEL_COST * travel[:, None])
        k = int(np.argmin(total.min(axis=1)))
        if final_cost < total[k].min():
            k = final_k
        if np.isfinite(min(total[k].min(), final_cost)):
            self.contact, path = k, route(k)
        else:  # nothing worth doing from here: walk toward the open workspace and look again
            self.contact, path = None, np.array([agent_b, *routes.to_open(origin, rot)])
        self.path = (np.clip(origin + path @ rot.T, *BOUNDS) - origin) @ rot
        self.mode, self._progress, self._stalled, self._pushed = "move", 0.0, 0, 0

    def _best_final_push(self, cog, angle, travel):
        """The final push nearest to the current pose, with its cost: a plan must not ignore
        the option the push costs themselves count on."""
        t = self.tables
        z = _error_coords(cog, angle)
        dist, idx = t.final_tree.query(z, k=NEIGHBOURS, distance_upper_bound=FINAL_RADIUS)
        idx = np.minimum(idx, t.final_tree.n - 1)  # misses have dist = inf
        k = t.final_contact[idx]
        cost = ERROR_COST * dist + PUSH_COST * t.final_length[idx] + TRAVEL_COST * travel[k]
        cost = np.where(self._usable[k], cost, np.inf)
        best = int(np.argmin(cost))
        return int(k[best]), float(cost[best])

    def _push_costs(self, cog, angle, rot, contacts=None, travel=None, bound=np.inf):
        """``(K, D)`` cost of pushing each contact by each ``PUSH_GRID`` length and finishing
        from there: push effort + the cheaper of stopping (error cost) and one final push
        (distance to the final-push set + walking to its contact + its length). Pushes that take
        the block into a wall or the agent off the workspace cost ``inf``.

        Given ``travel`` (per contact), entries that cannot beat ``bound`` or the best
        stop-branch plan skip the final-push search, which is the expensive part.
        """
        t = self.tables
        sel = slice(None) if contacts is None else contacts
        new_cog = cog + t.disp[sel] @ rot.T
        new_angle = angle + t.phi[sel]
        z = _error_coords(new_cog, new_angle)
        effort = np.broadcast_to(PUSH_COST * PUSH_GRID, new_angle.shape)
        cost = ERROR_COST * np.linalg.norm(z - self._goal_z, axis=-1) + effort
        ok = self._feasible(new_cog, new_angle, t.contacts.pusher[sel])
        cost[~ok] = np.inf
        least = effort if travel is None else effort + TRAVEL_COST * travel[sel, None]
        ask = ok & (least < min(bound, float((cost + least - effort).min())))
        if ask.any():
            first = np.broadcast_to(np.arange(len(t.phi))[sel][:, None], ask.shape)[ask]
            final = self._final_cost(z[ask], first) + effort[ask]
            cost[ask] = np.minimum(cost[ask], final)
        return cost

    def _final_cost(self, z: np.ndarray, first: np.ndarray) -> np.ndarray:
        """Cost of the best final push from poses ``z`` reached by pushing at ``first``."""
        t = self.tables
        dist, idx = t.final_tree.query(z, k=NEIGHBOURS, distance_upper_bound=FINAL_RADIUS)
        found = idx < t.final_tree.n
        idx = np.where(found, idx, 0)
        contact = t.final_contact[idx]
        final = (
            ERROR_COST * dist
            + TRAVEL_COST * t.switch[first[:, None], contact]
            + PUSH_COST * t.final_length[idx]
        )
        final[~(found & self._usable[contact])] = np.inf
        return final.min(axis=1)

    @staticmethod
    def _feasible(cog, angle, pusher_b) -> np.ndarray:
        """Every pose up to each push length keeps the block inside the walls and the agent on
        the workspace."""
        pusher = pusher_b - COG
        c, s = np.cos(angle), np.sin(angle)
        px = cog[..., 0] + c * pusher[:, None, 0] - s * pusher[:, None, 1]
        py = cog[..., 1] + s * pusher[:, None, 0] + c * pusher[:, None, 1]
        ok = _inside_walls(cog, angle) & _on_workspace(np.stack((px, py), axis=-1))
        ok[:, 0] = True  # where the block is now is no reason to rule anything out
        return np.logical_and.accumulate(ok, axis=1)

    # -------------------------------------------------------------- travel

    def _travel(self, agent_b: np.ndarray, origin: np.ndarray, rot: np.ndarray):
        """Travel from the agent to touching each contact, and a builder of its way-points."""
        t, c = self.tables, self.contacts
        ways = self._ways(origin, rot)
        if self._at_contact(agent_b) and ways.standard:
            i = self.touching
            travel = np.where(self._usable, t.switch[i], np.inf)
            around = _Routes(self, c.approach[i], ways)

            def from_contact(k: int) -> np.ndarray:
                slide = float(np.linalg.norm(c.pusher[i] - c.pusher[k]))
                if c.group[i] == c.group[k] and t.switch[i, k] >= slide:
                    return np.array((agent_b, c.pusher[k]))
                return np.array([agent_b, *around.to_contact(k)])

            return travel, from_contact, around

        start, back_off = self._route_start(agent_b)
        routes = _Routes(self, start, ways)
        travel = np.where(self._usable, back_off + routes.travel, np.inf)
        return travel, lambda k: np.array([agent_b, *routes.to_contact(k)]), routes

    def _ways(self, origin: np.ndarray, rot: np.ndarray) -> _Ways:
        """The way-point graph at this block pose: the standard one, or, near a wall, one
        whose off-workspace nodes are pulled back onto it (and kept only if still clear)."""
        t, c = self.tables, self.contacts
        world = origin + t.graph.nodes @ rot.T
        inside = _on_workspace(world)
        if inside.all():
            dist, nxt = t.graph.shortest(inside)
            return _Ways(t.graph.nodes, inside, dist, nxt, t.node_to_approach, CLEARANCE - 2.0)
        nodes = (np.clip(world, *BOUNDS) - origin) @ rot
        clearance = AGENT_RADIUS + 3.0
        usable = edge_distances(nodes).min(axis=1) >= clearance
        dist, nxt = t.graph.shortest(usable, nodes, clearance)
        seen = t.graph.visible(c.approach, nodes, clearance).T
        gap = np.linalg.norm(nodes[:, None] - c.approach[None], axis=-1)
        return _Ways(nodes, usable, dist, nxt, np.where(seen, gap, np.inf), clearance)

    def _at_contact(self, agent_b: np.ndarray) -> bool:
        if self.touching is None:
            return False
        return float(np.linalg.norm(self.contacts.pusher[self.touching] - agent_b)) < 6.0

    @staticmethod
    def _route_start(agent_b: np.ndarray):
        """Where travel starts: the agent itself or, when it is close to the block, the point it
        backs off to, straight away from the nearest face."""
        d = edge_distances(agent_b[None])[0]
        if d.min() >= CLEARANCE - 2.0:
            return agent_b, 0.0
        e = int(np.argmin(d))
        a, b = TEE_OUTLINE[e], TEE_OUTLINE[(e + 1) % len(TEE_OUTLINE)]
        u = np.clip(np.dot(agent_b - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        nearest = a + u * (b - a)
        out = (agent_b - nearest) / max(float(np.linalg.norm(agent_b - nearest)), 1e-9)
        back = nearest + out * (CLEARANCE + 1.0)
        return back, float(np.linalg.norm(back - agent_b))

    # -------------------------------------------------------------- execute

    def _follow_route(self, agent: np.ndarray, origin: np.ndarray, rot: np.ndarray):
        """Carrot on the route: the target runs ``ROUTE_LEAD`` ahead of the agent's projection."""
        agent_b = (agent - origin) @ rot
        path = self.path
        seg = path[1:] - path[:-1]
        seg_len = np.linalg.norm(seg, axis=1)
        u = np.clip(np.sum((agent_b - path[:-1]) * seg, 1) / np.maximum(seg_len**2, 1e-9), 0, 1)
        i = int(np.argmin(np.linalg.norm(path[:-1] + u[:, None] * seg - agent_b, axis=1)))
        along = float(seg_len[:i].sum() + u[i] * seg_len[i])
        self._stalled = self._stalled + 1 if along < self._progress + 0.5 else 0
        self._progress = max(self._progress, along)
        if self._stalled > STALL_STEPS:  # e.g. the way runs off the workspace: go elsewhere
            if self.contact is not None:
                same_face = self.contacts.group == self.contacts.group[self.contact]
                self._blocked[same_face] = self._step + BLOCKED_STEPS
            self.contact, self.mode = None, "plan"
            return None
        if seg_len.sum() - along < ARRIVED:
            self.mode = "plan" if self.contact is None else "push"
            return None
        goal_along = min(float(seg_len.sum()), along + ROUTE_LEAD * self.speed)
        cum = np.concatenate(([0.0], np.cumsum(seg_len)))
        j = min(int(np.searchsorted(cum, goal_along, side="right")) - 1, len(seg) - 1)
        point_b = path[j] + (goal_along - cum[j]) / max(seg_len[j], 1e-9) * seg[j]
        return origin + rot @ point_b

    def _push(self, origin, angle, rot):
        """Push along the modelled arc; each step re-choose the contact point on the same face
        and the remaining length (zero ends the push)."""
        c = self.contacts
        self.touching = self.contact
        cog = origin + rot @ COG
        face = np.flatnonzero(c.group == c.group[self.contact])
        near = face[np.abs(face - self.contact) <= 2]
        cost = self._push_costs(cog, angle, rot, contacts=near)
        slide = np.linalg.norm(c.pusher[near] - c.pusher[self.contact], axis=1)
        cost += SLIDE_COST * slide[:, None]
        cost[:, 0] += STOP_MARGIN
        i, j = np.unravel_index(np.argmin(cost), cost.shape)
        if j == 0 or not np.isfinite(cost[i, j]):
            if self._pushed == 0:  # planned here, yet nothing to do here: look elsewhere
                self._blocked[near] = self._step + 2
            self.mode = "plan"
            return None
        j = int(np.flatnonzero(cost[i] <= cost[i, j] + TIE)[-1])  # the cost is flat on the arc
        k = int(near[i])
        self.contact = self.touching = k
        self._pushed += 1
        step = min(float(PUSH_GRID[j]), PUSH_LEAD * self.speed)
        disp, phi = push_motion(c.normal[k], np.array(c.lever[k]), np.array(step), BLOCK_MOMENT)
        return cog + rot @ disp + rotation(angle + float(phi)) @ (c.pusher[k] - COG)
