"""People walking through a world: dynamic pymunk discs that the lasers see and the truth leaves out.

Each person walks from goal to goal of the world's free space, along a
wavefront path on a :data:`PLAN_CELL_M` grid of the floor kept
:data:`PERSON_RADIUS_M` plus a margin from the walls; the goals come from the
run's random stream. A person looks ahead before every physics step: a robot or
another person in the way within :data:`LOOKAHEAD_M` makes them wait, and after
:data:`PATIENCE_S` of waiting (or of no progress) they turn back towards a new
goal. Their velocity is set in pymunk's ``velocity_func`` every step and is zero
while anything is ahead, so a person never pushes a robot, let alone through a
wall. Real maps show what they leave: traces where the lasers saw them, holes
where they stood when the map was cleared.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
import pymunk

from mapping import OccupancyGrid
from sim.explore import backtrack, wavefront

PERSON_RADIUS_M = 0.2
PERSON_MASS_KG = 70.0
#: The walking paths' grid.
PLAN_CELL_M = 0.2
#: The free gap ahead (surface to surface) a person keeps to whatever is in the way.
LOOKAHEAD_M = 0.5
#: How long a person waits for the way to clear (or tries to get on) before turning back.
PATIENCE_S = 3.0
#: A waypoint counts as reached this close.
REACHED_M = 0.15
#: Goals are at least this many grid steps away, so people cross rooms rather than shuffle.
MIN_GOAL_STEPS = 10
#: Collision group of the people's shapes (the robots take 1..N, so this stays clear of them).
PEOPLE_GROUP = 1 << 20


class Person:
    """One walker: a dynamic disc whose velocity the crowd sets before each physics step."""

    def __init__(self, space: pymunk.Space, xy: tuple[float, float]) -> None:
        self.body = pymunk.Body(PERSON_MASS_KG, math.inf)
        self.body.position = xy
        self.shape = pymunk.Circle(self.body, PERSON_RADIUS_M)
        self.shape.friction = 0.0
        self.shape.elasticity = 0.0
        self.shape.filter = pymunk.ShapeFilter(group=PEOPLE_GROUP)
        self.velocity = (0.0, 0.0)
        self.body.velocity_func = self._velocity
        self.path: list[tuple[float, float]] = []
        self.stalled_s = 0.0
        self.best_m = math.inf  # the closest this person has come to the next waypoint
        space.add(self.body, self.shape)

    def _velocity(self, body, gravity, damping, dt) -> None:
        body.velocity = self.velocity
        body.angular_velocity = 0.0

    @property
    def xy(self) -> tuple[float, float]:
        p = self.body.position
        return float(p.x), float(p.y)


class Crowd:
    """The people of a run.

    Parameters
    ----------
    floor
        The world's truth: its free cells are where people may walk.
    count, speed_mps
        How many walk, and how fast (the world's ``people`` and ``people_speed_mps``).
    space
        The run's pymunk space; the people's bodies are added to it.
    rng
        The run's stream for the people: their starts and every goal.
    keep_clear_xy
        Points (the robots' starts) that no one starts within 1 m of.
    """

    def __init__(
        self,
        floor: OccupancyGrid,
        count: int,
        speed_mps: float,
        space: pymunk.Space,
        rng: np.random.Generator,
        keep_clear_xy: Sequence[tuple[float, float]] = (),
    ) -> None:
        self.speed_mps = float(speed_mps)
        self.rng = rng
        res = floor.resolution_m
        clearance = cv2.distanceTransform(floor.free.astype(np.uint8), cv2.DIST_L2, 5) * res
        step = max(1, round(PLAN_CELL_M / res))
        self._step = step
        self._res = res
        self._origin = (floor.spec.origin.x, floor.spec.origin.y)
        # A coarse cell is walkable when its centre keeps the person a margin clear of every wall.
        self.walkable = clearance[step // 2 :: step, step // 2 :: step] >= PERSON_RADIUS_M + 0.5 * PLAN_CELL_M
        cells = np.argwhere(self.walkable)
        self.people: list[Person] = []
        clear = [np.asarray(p, np.float64) for p in keep_clear_xy]
        for k in rng.permutation(len(cells)):
            xy = self._cell_xy(cells[k])
            if all(math.dist(xy, c) >= 1.0 for c in clear) and all(
                math.dist(xy, p.xy) >= 4 * PERSON_RADIUS_M for p in self.people
            ):
                self.people.append(Person(space, xy))
                if len(self.people) == count:
                    break

    def _cell_xy(self, rc) -> tuple[float, float]:
        r, c = rc
        s, res = self._step, self._res
        return (
            self._origin[0] + (c * s + s // 2 + 0.5) * res,
            self._origin[1] + (r * s + s // 2 + 0.5) * res,
        )

    def _cell_of(self, xy: tuple[float, float]) -> tuple[int, int]:
        s, res = self._step, self._res
        c = math.floor(((xy[0] - self._origin[0]) / res - s // 2) / s + 0.5)
        r = math.floor(((xy[1] - self._origin[1]) / res - s // 2) / s + 0.5)
        h, w = self.walkable.shape
        return min(max(r, 0), h - 1), min(max(c, 0), w - 1)

    def _plan(self, person: Person) -> None:
        """A path from where the person stands to a goal drawn from the walkable cells it reaches."""
        start = np.zeros(self.walkable.shape, bool)
        start[self._cell_of(person.xy)] = True
        dist = wavefront(start, self.walkable | start)
        goals = np.argwhere(dist >= MIN_GOAL_STEPS)
        if len(goals) == 0:
            goals = np.argwhere(dist > 0)
        if len(goals) == 0:
            person.path = []
            return
        r, c = goals[int(self.rng.integers(len(goals)))]
        person.path = [self._cell_xy(rc) for rc in backtrack(dist, int(r), int(c))[1:]]
        person.best_m = math.inf

    def circles(self) -> np.ndarray:
        """``(P, 3)``: each person's disc (x, y, radius), world metres."""
        return np.array([(*p.xy, PERSON_RADIUS_M) for p in self.people], np.float64).reshape(-1, 3)

    def steer(self, dt_s: float, robots: np.ndarray) -> None:
        """Set every person's velocity for the next physics step.

        ``robots`` ``(R, 3)``: the robots' discs (x, y, radius) that people give way to.
        """
        discs = np.concatenate([robots.reshape(-1, 3), self.circles()])
        n_robots = len(discs) - len(self.people)
        for k, person in enumerate(self.people):
            if not person.path:
                self._plan(person)
                if not person.path:
                    person.velocity = (0.0, 0.0)
                    continue
            x, y = person.xy
            gx, gy = person.path[0]
            to_go = math.hypot(gx - x, gy - y)
            if to_go < REACHED_M:
                person.path.pop(0)
                person.stalled_s = 0.0
                person.best_m = math.inf
                person.velocity = (0.0, 0.0)
                continue
            ux, uy = (gx - x) / to_go, (gy - y) / to_go
            others = np.delete(discs, n_robots + k, axis=0)
            rx, ry = others[:, 0] - x, others[:, 1] - y
            along = rx * ux + ry * uy
            across = np.abs(rx * uy - ry * ux)
            reach = others[:, 2] + PERSON_RADIUS_M
            blocked = bool(np.any((along > 0) & (along < reach + LOOKAHEAD_M) & (across < reach + 0.05)))
            if to_go < person.best_m - 0.01:
                person.best_m = to_go
                person.stalled_s = 0.0
            else:
                person.stalled_s += dt_s
            if person.stalled_s > PATIENCE_S:  # the way stays blocked, or a wall is: turn back
                self._plan(person)
                person.stalled_s = 0.0
                person.velocity = (0.0, 0.0)
                continue
            v = 0.0 if blocked else min(self.speed_mps, to_go / dt_s)
            person.velocity = (v * ux, v * uy)
