"""One CREATE episode: placing tools, stepping the physics, rewards and the end of the episode.

This is the game without gymnasium's spaces (the env in `env.py` adds those, the action set and
the observations); scripted policies and benchmarks drive it directly. Rewards and termination
are the original's (reference §3.3-3.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from actgen.envs.create.catalog import ToolSpec
from actgen.envs.create.levels import Level, build_scene
from actgen.envs.create.tools import build_tool
from actgen.envs.create.world import (
    HALF_SIZE,
    SUBSTEPS_PER_ACTION,
    Thing,
    inside_screen,
    to_world,
)

ALIVE_REWARD = 0.01
"""Every step, the last one included (`default_reward`)."""
BLOCKED_PENALTY = -0.01
"""A placement too close to an earlier tool, or onto something (`blocked_action_reward`)."""
GOAL_REWARD = 10.0
PLACED_TOOL_COST = 0.1
"""The goal and sub-goal rewards shrink by this much per tool placed so far."""
OVERLAP_DISTANCE = 0.3
"""A tool may not be placed within this distance ([-1, 1] units, 12.6 px) of an earlier one."""
MOVE_THRESHOLD = 0.03 * math.sqrt(8) * HALF_SIZE
"""px: the target counts as hit once it has moved this far (0.03 of the screen diagonal)."""
STOPPED_SPEED = 0.05
"""px/s: below this for every moving object, the scene has stopped."""
STOPPED_STEPS = 2
"""The episode ends the second time (not necessarily in a row) the scene is seen stopped."""


@dataclass(frozen=True)
class Placement:
    """A tool that was placed: where (in [-1, 1]²) and what."""

    tool: ToolSpec
    position: tuple[float, float]
    thing: Thing


@dataclass(frozen=True)
class StepResult:
    reward: float
    terminated: bool
    truncated: bool
    placed: bool
    blocked: bool


class CreateGame:
    """A level being played: `reset` starts an episode (call it first), `act` places a tool and runs 40 physics steps."""

    def __init__(self, level: Level):
        self.level = level

    def reset(self, rng: np.random.Generator) -> None:
        self.scene = build_scene(self.level, rng)
        world = self.scene.world
        self.placements: list[Placement] = []
        self.steps = 0
        self.stopped_count = 0
        self.target_start = tuple(self.scene.target.body.position)
        self.target_hit = self.scene.marker is None
        self.goal_hit = False
        self.reached: set[Thing] = set()
        """The sub-goals reached so far (each pays once, and leaves the world)."""
        self.goal_contact = world.watch(self.scene.target.shapes[0], self.scene.goal.shapes[0])
        self.marker_contact = world.watch(self.scene.marker.shapes[0], self.scene.target.shapes[0]) if self.scene.marker else None

    def act(self, tool: ToolSpec, position: tuple[float, float]) -> StepResult:
        """Place `tool` at `position` (in [-1, 1]², clipped), then simulate one agent step."""
        position = (float(np.clip(position[0], -1.0, 1.0)), float(np.clip(position[1], -1.0, 1.0)))
        self.steps += 1
        placed, blocked = self._place(tool, position)
        self.scene.world.advance(SUBSTEPS_PER_ACTION)
        reward = ALIVE_REWARD + (BLOCKED_PENALTY if blocked else 0.0) + self._progress_reward()
        truncated = self.steps >= self.level.max_steps
        return StepResult(reward, self._has_ended(), truncated, placed, blocked)

    def _place(self, tool: ToolSpec, position: tuple[float, float]) -> tuple[bool, bool]:
        """(placed, blocked)."""
        if tool.is_no_op:
            return False, False
        if any(math.dist(position, earlier.position) <= OVERLAP_DISTANCE for earlier in self.placements):
            return False, True
        thing = build_tool(tool, to_world(position))
        if self.scene.world.overlaps(thing):
            return False, True
        self.scene.world.add(thing)
        self.placements.append(Placement(tool, position, thing))
        return True, False

    def _progress_reward(self) -> float:
        """The one-off rewards earned this step: target hit, goal, sub-goals."""
        scene, reward = self.scene, 0.0
        if not self.target_hit and self._target_moved() and (not self.level.marker_must_hit or self.marker_contact.touched):
            self.target_hit = True
            reward += self.level.target_reward
        at_goal = self.goal_contact.touched or scene.world.touching(scene.target.shapes[0], scene.goal.shapes[0])
        if self.target_hit and not self.goal_hit and at_goal:
            self.goal_hit = True
            reward += GOAL_REWARD - PLACED_TOOL_COST * len(self.placements)
        reward += self._subgoal_reward(scene.target, scene.target_subgoals)
        if scene.marker is not None:
            reward += self._subgoal_reward(scene.marker, scene.marker_subgoals)
        return reward

    def _subgoal_reward(self, ball: Thing, subgoals: list[Thing]) -> float:
        reached = [subgoal for subgoal in subgoals if subgoal not in self.reached and self.scene.world.touching(ball.shapes[0], subgoal.shapes[0])]
        for subgoal in reached:
            self.reached.add(subgoal)
            self.scene.world.remove(subgoal)
        return len(reached) * max(0.0, self.level.subgoal_reward - PLACED_TOOL_COST * len(self.placements))

    def _target_moved(self) -> bool:
        return math.dist(self.scene.target.body.position, self.target_start) > MOVE_THRESHOLD

    def _has_ended(self) -> bool:
        """Whether the episode has ended (apart from the step limit); counts the steps that end still."""
        scene = self.scene
        if not inside_screen(scene.target.body.position):
            return True
        if scene.marker is not None and not self.target_hit and not inside_screen(scene.marker.body.position):
            return True
        if all(thing.body.velocity.length < STOPPED_SPEED for thing in scene.movers):
            self.stopped_count += 1
        return self.stopped_count >= STOPPED_STEPS
