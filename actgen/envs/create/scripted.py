"""Scripted tool sequences for Push, Navigate and Obstacle: proof that the levels are solvable as built.

The scripts place cannons, the one tool whose effect can be computed in closed form: a ball that
touches a cannon is put at its muzzle and shot along the barrel at force / mass, then flies on a
parabola. A script aims by trying all 168 cannon tools (24 angles x 7 forces) on that parabola:

- a *knock*: a cannon in the marker's flight that shoots it into the target, so that the target
  is pushed sideways, towards the goal's side;
- a *goal shot*: a cannon right beside the target, on that side, that the knocked target rolls
  into and that shoots it into the goal (Push, Navigate; in Obstacle a ramp leads to the goal);
- a *lob* (Navigate): a cannon under the falling marker that throws it over the floor that blocks
  it, down past the target's far side where a knock can catch it;
- *buckets* (Obstacle) under the two chutes of crates, so the crates neither block the marker
  nor land in front of the goal.

A knock is planned whenever the marker flies free (touching nothing), from its predicted flight.
The scripts may use any tool of the catalogue: `play` runs one in an env from `scripted_env`,
where every tool is available.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import pymunk

from actgen.baseline import Baselines, RandomPlayer
from actgen.config import RunConfig
from actgen.envs.action_sets import FixedSet, UniformSets
from actgen.envs.create.catalog import NO_OP_ID, ToolSpec, tool, tool_catalog
from actgen.envs.create.env import CreateEnv
from actgen.envs.create.game import OVERLAP_DISTANCE, CreateGame
from actgen.envs.create.objects import BALL_MASS, BALL_RADIUS
from actgen.envs.create.tools import CANNON_SIZE, build_tool
from actgen.envs.create.world import (
    GRAVITY,
    TIME_STEP,
    WORLD_SIZE,
    Point,
    Thing,
    World,
    to_normalized,
)
from actgen.errors import UserError

FLIGHT_STEPS = 600
"""Physics steps of flight considered (20 s)."""
CONTACT_DISTANCE = 2 * BALL_RADIUS
"""Centre distance at which two level balls touch."""
SOLID_HIT = BALL_RADIUS
"""px: a knock's flight must pass this close to the target's centre (a graze is too easily missed)."""
MIN_PUSH = 0.5
"""A knock must push the target sideways: the contact normal's x part at least this (a hit from
straight above only presses the target into its floor)."""
GOAL_AIM = 4.0
"""px: a goal shot must pass this close to the goal's centre."""
CLEARANCE = BALL_RADIUS + 1.0
"""px: how far a flight keeps its ball's centre from the scenery (a margin for small aim errors)."""
CLEARANCE_STRIDE = 3
"""Check every this-many points of a flight against the scenery."""
GAP = 0.6
"""px between a cannon beside the target and the target or its floor."""
KNOCK_SPACING = 2.0
"""px along the marker's predicted flight between the knock cannon positions tried."""
KNOCK_LEAD = 2 * BALL_RADIUS + 2.0
"""px: a knock cannon goes at least this far ahead of the marker (it may not be placed on it)."""
LOB_LANDING = (12.0, 30.0)
"""px beyond the target (on its far side from the goal) where a lob should bring the marker down."""
LOB_HEIGHT = (0.0, 12.0)
"""px above the target's centre where a lob should pass through that landing zone."""
BUCKET_ID = next(spec.id for spec in tool_catalog() if spec.type == "Bucket" and spec.angle == 0.0 and spec.length == 7.0)
"""An upright bucket of circumradius 7 (a 9.9 px square): wide enough for a crate."""
OBSTACLE_BUCKETS = ((-0.7, -0.2), (0.25, 0.45))
"""Under the exits of Obstacle's two chutes of crates, in [-1, 1]²."""

Action = tuple[ToolSpec, Point]
"""A tool and where to place it, in [-1, 1]²."""
NO_OP = tool(NO_OP_ID)
WAIT: Action = (NO_OP, (0.0, 0.0))


def all_tools_set() -> FixedSet:
    """Every tool, the no-op first: index i + 1 is tool i (for i < 2365)."""
    return FixedSet(np.array([NO_OP_ID, *range(NO_OP_ID)], dtype=np.int64))


def index_in_all_tools(spec: ToolSpec) -> int:
    return 0 if spec.is_no_op else spec.id + 1


@cache
def _cannons() -> tuple[tuple[ToolSpec, ...], np.ndarray]:
    """The cannon tools, and their flights from a cannon at the origin: [168, FLIGHT_STEPS + 1, 2] px."""
    cannons = tuple(spec for spec in tool_catalog() if spec.type == "Cannon")
    directions = np.array([(math.cos(spec.angle), math.sin(spec.angle)) for spec in cannons])
    speeds = np.array([spec.force / BALL_MASS for spec in cannons])[:, None]
    flights = np.stack([flight(CANNON_SIZE[0] / 2 * d, s * d) for d, s in zip(directions, speeds)])
    return cannons, flights


def flight(start, velocity, steps: int = FLIGHT_STEPS) -> np.ndarray:
    """[steps + 1, 2]: a free ball's positions, integrated as pymunk does (velocity first, then position)."""
    n = np.arange(steps + 1, dtype=np.float64)[:, None]
    drop = np.asarray(GRAVITY) * TIME_STEP**2 * n * (n + 1) / 2
    return np.asarray(start, dtype=np.float64) + n * TIME_STEP * np.asarray(velocity, dtype=np.float64) + drop


def cannon_half_extent(spec: ToolSpec) -> tuple[float, float]:
    """Half the width and height of a cannon's turned box, px."""
    cos, sin = abs(math.cos(spec.angle)), abs(math.sin(spec.angle))
    along, across = CANNON_SIZE[0] / 2, CANNON_SIZE[1] / 2
    return along * cos + across * sin, along * sin + across * cos


def _first_within(paths: np.ndarray, point, distance: float) -> np.ndarray:
    """For each path of [n, steps, 2], the first step within `distance` of `point`, or -1."""
    within = np.hypot(*np.moveaxis(paths - np.asarray(point), -1, 0)) <= distance
    return np.where(within.any(axis=1), within.argmax(axis=1), -1)


@dataclass(frozen=True)
class Candidate:
    score: float
    spec: ToolSpec
    centre: Point
    path: np.ndarray
    """The flight the cannon gives, up to where it should arrive (checked against the scenery)."""


class Planner:
    """Aims cannons in one game's current scene."""

    def __init__(self, game: CreateGame):
        self.game = game
        self.world = game.scene.world
        self.target = self._resting_target()
        shapes = [shape for thing in self.world.things for shape in thing.shapes]
        self.solid = [shape for shape in shapes if shape.body.body_type == pymunk.Body.STATIC and not shape.sensor]

    def knock(self, centres: list[Point], side: float) -> Candidate | None:
        """The cannon among `centres` that shoots the marker into the target, pushing it hardest to `side` (±1)."""
        cannons, flights = _cannons()
        candidates = []
        for centre in centres:
            paths = flights + np.asarray(centre)
            contact = _first_within(paths, self.target, CONTACT_DISTANCE)
            solid = _first_within(paths, self.target, SOLID_HIT) >= 0
            for index in np.flatnonzero((contact >= 0) & solid):
                normal = (np.asarray(self.target) - paths[index, contact[index]]) / CONTACT_DISTANCE
                push = side * float(normal[0])
                if push >= MIN_PUSH:
                    candidates.append(Candidate(push, cannons[index], centre, paths[index, : contact[index]]))
        return self._best(candidates)

    def goal_shot(self, side: float) -> Candidate | None:
        """A cannon just beside the target on `side`, which shoots the target into the goal when knocked into it."""
        cannons, flights = _cannons()
        goal = np.asarray(self.game.scene.goal.position)
        candidates = []
        for index, spec in enumerate(cannons):
            centre = self._beside_target(spec, side)
            path = flights[index] + np.asarray(centre)
            distances = np.hypot(*(path - goal).T)
            closest = int(distances.argmin())
            if distances[closest] <= GOAL_AIM:
                candidates.append(Candidate(-float(distances[closest]), spec, centre, path[:closest]))
        return self._best(candidates)

    def lob(self, centres: list[Point], side: float) -> Candidate | None:
        """A cannon among `centres` that throws the marker down through the landing zone beyond the
        target (opposite `side`), where a knock towards `side` can catch it; the steepest such throw."""
        cannons, flights = _cannons()
        low, high = self.target[0] - side * LOB_LANDING[0], self.target[0] - side * LOB_LANDING[1]
        x_range = (min(low, high), max(low, high))
        y_range = (self.target[1] + LOB_HEIGHT[0], self.target[1] + LOB_HEIGHT[1])
        candidates = []
        for centre in centres:
            paths = flights + np.asarray(centre)
            x, y = paths[..., 0], paths[..., 1]
            inside = (x >= x_range[0]) & (x <= x_range[1]) & (y >= y_range[0]) & (y <= y_range[1])
            for index in np.flatnonzero(inside.any(axis=1)):
                arrival = int(inside[index].argmax())
                descent = paths[index, arrival] - paths[index, max(arrival - 1, 0)]
                steepness = -float(descent[1]) / (float(np.hypot(*descent)) or 1.0)
                candidates.append(Candidate(steepness, cannons[index], centre, paths[index, :arrival]))
        return self._best(candidates)

    def free_flight_points(self, ball: Thing) -> list[Point]:
        """Points along the ball's predicted free flight, from a little ahead of it until it would hit
        something, KNOCK_SPACING apart: where a cannon would catch it."""
        body = ball.body
        path = flight(tuple(body.position), tuple(body.velocity))
        blocked = next((i for i in range(0, len(path), CLEARANCE_STRIDE) if not self._clear(path[i : i + 1])), len(path))
        path = path[:blocked]
        travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        marks = np.arange(KNOCK_LEAD, travelled[-1] if len(travelled) else 0.0, KNOCK_SPACING)
        return [tuple(path[i]) for i in np.searchsorted(travelled, marks)]

    def flies_free(self, ball: Thing) -> bool:
        """Whether the ball touches nothing solid now."""
        return not any(not hit.shape.sensor for hit in self.world.space.shape_query(ball.shapes[0]))

    def _best(self, candidates: list[Candidate]) -> Candidate | None:
        for candidate in sorted(candidates, key=lambda c: -c.score):
            if self._placeable(candidate.spec, candidate.centre) and self._clear(candidate.path):
                return candidate
        return None

    def _clear(self, path: np.ndarray) -> bool:
        """Whether a ball following `path` stays on screen (leaving it ends the episode) and off the scenery."""
        if not ((path > 0.0) & (path < WORLD_SIZE)).all():
            return False
        points = path[::CLEARANCE_STRIDE]
        return all(shape.point_query(tuple(point)).distance > CLEARANCE for point in points for shape in self.solid)

    def _placeable(self, spec: ToolSpec, centre: Point) -> bool:
        position = to_normalized(centre)
        if not all(-1.0 <= value <= 1.0 for value in position):
            return False
        if any(math.dist(position, earlier.position) <= OVERLAP_DISTANCE for earlier in self.game.placements):
            return False
        return not self.world.overlaps(build_tool(spec, centre))

    def _resting_target(self) -> Point:
        """Where the target rests: on the surface below it (it starts just above its floor)."""
        target = self.game.scene.target
        return target.body.position.x, landing_height(self.world, target) + BALL_RADIUS

    def _beside_target(self, spec: ToolSpec, side: float) -> Point:
        half_width, half_height = cannon_half_extent(spec)
        x, y = self.target
        return x + side * (BALL_RADIUS + half_width + GAP), max(y, y - BALL_RADIUS + half_height + GAP)


def landing_height(world: World, ball: Thing) -> float:
    """px: the top of the first solid surface straight below a ball (0 if none)."""
    here = ball.body.position
    top = (here.x, here.y + BALL_RADIUS)  # a query that starts touching a surface misses it
    hits = world.space.segment_query(top, (here.x, 0.0), BALL_RADIUS, pymunk.ShapeFilter())
    return max((hit.point.y for hit in hits if hit.shape is not ball.shapes[0] and not hit.shape.sensor), default=0.0)


def _action(candidate: Candidate) -> Action:
    return candidate.spec, to_normalized(candidate.centre)


def _goal_side(game: CreateGame) -> float:
    return 1.0 if game.scene.goal.position[0] > game.scene.target.body.position.x else -1.0


class Script:
    """A scripted player: `act(game)` gives the next tool and placement."""

    def reset(self) -> None:
        """Forget the last episode (call before each one)."""
        self.queue: list[Action] = []
        self.knocked = False

    def act(self, game: CreateGame) -> Action:
        if game.steps == 0:
            self.queue = self.opening(game)
        if self.queue:
            return self.queue.pop(0)
        return self._knock(game) or WAIT

    def opening(self, game: CreateGame) -> list[Action]:
        """The placements of the first steps."""
        return []

    def _knock(self, game: CreateGame) -> Action | None:
        """A knock from the marker's predicted flight, once (when the marker flies free)."""
        if self.knocked or game.target_hit:
            return None
        planner = Planner(game)
        marker = game.scene.marker
        if not planner.flies_free(marker):
            return None
        knock = planner.knock(planner.free_flight_points(marker), _goal_side(game))
        if knock is None:
            return None
        self.knocked = True
        return _action(knock)


class PushScript(Script):
    """Push: the goal shot beside the target; the knock comes from the marker's fall."""

    def opening(self, game: CreateGame) -> list[Action]:
        goal_shot = Planner(game).goal_shot(_goal_side(game))
        return [_action(goal_shot)] if goal_shot else []


class NavigateScript(Script):
    """Navigate: a lob throws the marker over the blocking floor, then the goal shot; the knock
    comes from the lob's flight."""

    def opening(self, game: CreateGame) -> list[Action]:
        planner, side = Planner(game), _goal_side(game)
        marker = game.scene.marker
        here = marker.body.position
        column = [(here.x, float(y)) for y in np.arange(here.y - KNOCK_LEAD, landing_height(planner.world, marker) + BALL_RADIUS, -1.0)]
        plan = [planner.lob(column, side), planner.goal_shot(side)]
        return [_action(candidate) for candidate in plan if candidate is not None]


class ObstacleScript(Script):
    """Obstacle: buckets catch the crates; the knock comes when the marker falls free at the right;
    the knocked target rolls down the ramp to the goal."""

    def opening(self, game: CreateGame) -> list[Action]:
        return [(tool(BUCKET_ID), position) for position in OBSTACLE_BUCKETS]


SCRIPTS = {"push": PushScript, "navigate": NavigateScript, "obstacle": ObstacleScript}


def scripted_env(level: str, **options) -> CreateEnv:
    """An env of `level` in which every tool is available, for the level's script."""
    return CreateEnv(level, action_sampler=all_tools_set(), **options)


def play(env: CreateEnv, script: Script, seed: int, on_step: Callable[[CreateEnv], None] | None = None) -> float:
    """One seeded episode of `script` in `env` (from `scripted_env`); its score (1.0: the goal was reached)."""
    env.reset(seed=seed)
    script.reset()
    while True:
        spec, position = script.act(env.game)
        *_, terminated, truncated, info = env.step({"index": index_in_all_tools(spec), "position": np.asarray(position, dtype=np.float32)})
        if on_step is not None:
            on_step(env)
        if terminated or truncated:
            return info["score"]


class ScriptedPlayer:
    """A level's script as a player of `actgen baseline`, in an env of every tool (`scripted_env`)."""

    def __init__(self, env: CreateEnv, seed: int):
        level = env.level.name.lower()
        if level not in SCRIPTS:
            raise UserError(f"CREATE has no script for the {level} level (scripts: {', '.join(SCRIPTS)})")
        self.env, self.script = env, SCRIPTS[level]()

    def __call__(self, obs: np.ndarray) -> dict[str, Any]:
        if self.env.game.steps == 0:
            self.script.reset()
        spec, position = self.script.act(self.env.game)
        return {"index": index_in_all_tools(spec), "position": np.asarray(position, dtype=np.float32)}


def _split_env(run: RunConfig, actions: np.ndarray) -> CreateEnv:
    """The run's level with sets of `actions` of the evaluation's size (the no-op in slot 0)."""
    return CreateEnv(run.create.level, UniformSets(actions[actions != NO_OP_ID], run.sampling.eval_set_size), observation="state")


BASELINES = Baselines(
    make_env=_split_env,
    players={"random": RandomPlayer, "scripted": ScriptedPlayer},
    own_envs={"scripted": lambda run, actions: scripted_env(run.create.level, observation="state")},
)
"""`actgen baseline --env create --policy random|scripted`: the scripts place cannons and buckets
(training tools) whatever the split, so their score is the same on every split."""
