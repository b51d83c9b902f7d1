"""Our vectorised grid world against minigrid's `CrossingEnv`, the field's reference dynamics.

minigrid is given our layout (a lava river, the goal, an empty opening) and driven primitive by
primitive, as the paper's code drives it: set the agent's direction, then "forward". After every
macro-action both must agree on the agent's position, termination, truncation, reward (ours pays
the sub-goal bonus, which minigrid does not know) and the observation (minigrid's object-type
channel with the agent drawn in; our sub-goal code 11 is minigrid's empty 1).
"""

from __future__ import annotations

from collections import Counter, deque

import numpy as np
import pytest
from minigrid.core.grid import Grid
from minigrid.core.world_object import Goal, Lava
from minigrid.envs import CrossingEnv
from minigrid.wrappers import FullyObsWrapper

from actgen.envs.gridworld.dynamics import (
    AGENT,
    DEFAULT_MAX_STEPS,
    DIRECTION_DELTAS,
    EMPTY,
    GOAL,
    MOVES_PER_ACTION,
    NUM_ACTIONS,
    SIZE,
    START,
    SUBGOAL,
    SUBGOAL_REWARD,
    macro_moves,
)
from actgen.envs.gridworld.env import GridworldVector

EPISODES_PER_LAYOUT = 6
MAX_MACRO_ACTIONS = DEFAULT_MAX_STEPS // MOVES_PER_ACTION


class MinigridCrossing:
    """One minigrid CrossingEnv laid out like our grid, stepped one macro-action at a time."""

    def __init__(self, vertical: bool, river: int, opening: int):
        self.env = CrossingEnv(size=SIZE, num_crossings=1, max_steps=DEFAULT_MAX_STEPS)
        self.env.reset(seed=0)
        grid = Grid(SIZE, SIZE)
        grid.wall_rect(0, 0, SIZE, SIZE)
        grid.set(*GOAL, Goal())
        for along in range(1, SIZE - 1):
            grid.set(*((river, along) if vertical else (along, river)), Lava())
        self.opening = (river, opening) if vertical else (opening, river)
        grid.set(*self.opening, None)
        self.env.grid = grid
        self.env.agent_pos = START
        self.env.agent_dir = 0
        self.env.step_count = 0
        self.observer = FullyObsWrapper(self.env)
        self.opening_entered = False
        self.done = False

    def macro_step(self, action_id: int) -> tuple[float, bool, bool, dict[str, int]]:
        """Execute the five moves (stopping when the episode ends): reward, terminated, truncated, events."""
        reward, terminated, truncated = 0.0, False, False
        events = Counter()
        for move in macro_moves(action_id):
            before = tuple(self.env.agent_pos)
            self.env.agent_dir = int(move)
            _, primitive_reward, terminated, truncated, _ = self.env.step(self.env.actions.forward)
            reward += primitive_reward
            events["blocked"] += tuple(self.env.agent_pos) == before
            if tuple(self.env.agent_pos) == self.opening and not self.opening_entered:
                self.opening_entered = True
                reward += SUBGOAL_REWARD
                events["subgoal"] += 1
            if terminated or truncated:
                break
        self.done = terminated or truncated
        return reward, terminated, truncated and not terminated, events

    def observation(self) -> np.ndarray:
        return self.observer.observation({})["image"][:, :, 0].reshape(-1)

    def next_moves_to_goal(self) -> list[int]:
        """The moves of a shortest lava-free path from the agent to the goal (breadth-first search)."""
        start = tuple(self.env.agent_pos)
        previous = {start: None}
        queue = deque([start])
        while queue:
            cell = queue.popleft()
            if cell == GOAL:
                break
            for move, (dx, dy) in enumerate(DIRECTION_DELTAS):
                nxt = (cell[0] + dx, cell[1] + dy)
                content = self.env.grid.get(*nxt)
                if nxt not in previous and (content is None or content.type == "goal"):
                    previous[nxt] = (cell, move)
                    queue.append(nxt)
        moves, cell = [], GOAL
        while previous[cell] is not None:
            cell, move = previous[cell]
            moves.append(move)
        return moves[::-1]


def choose_macro(style: str, reference: MinigridCrossing, rng: np.random.Generator) -> int:
    """A macro-action id: uniform, a noisy walk along the shortest path, or mostly into the walls."""
    if style == "uniform":
        return int(rng.integers(NUM_ACTIONS))
    if style == "planner":
        moves = (reference.next_moves_to_goal() + list(rng.integers(4, size=MOVES_PER_ACTION)))[:MOVES_PER_ACTION]
        noisy = rng.random(MOVES_PER_ACTION) < 0.15
        moves = np.where(noisy, rng.integers(4, size=MOVES_PER_ACTION), moves)
    else:
        moves = np.where(rng.random(MOVES_PER_ACTION) < 0.9, rng.integers(2, 4, size=MOVES_PER_ACTION), rng.integers(4, size=MOVES_PER_ACTION))
    return int(np.dot(moves, 4 ** np.arange(MOVES_PER_ACTION)))


def test_grid_dynamics_agree_with_minigrid_crossing_env(all_layouts):
    vertical, river, opening = (np.repeat(column, EPISODES_PER_LAYOUT) for column in all_layouts)
    count = len(vertical)
    styles = np.array(["uniform", "planner", "walls"])[np.arange(count) % 3]
    references = [MinigridCrossing(*layout) for layout in zip(vertical, river, opening)]
    ours = GridworldVector(count)
    ours.reset(seed=0)
    ours.grid.set_layout(np.ones(count, dtype=bool), vertical, river, opening)
    rng = np.random.default_rng(2024)
    events, outcomes, goal_rewards = Counter(), Counter(), set()

    for _ in range(MAX_MACRO_ACTIONS):
        live = [i for i, reference in enumerate(references) if not reference.done]
        actions = np.zeros(count, dtype=np.int64)
        for i in live:
            actions[i] = choose_macro(styles[i], references[i], rng)
        step = ours.step(actions)
        for i in live:
            reward, terminated, truncated, macro_events = references[i].macro_step(int(actions[i]))
            events.update(macro_events)
            context = f"env {i}, layout {(vertical[i], river[i], opening[i])}, action {actions[i]}"
            expected_obs = references[i].observation()
            ours_obs = np.where(step.final_obs[i] == SUBGOAL, EMPTY, step.final_obs[i])
            np.testing.assert_array_equal(ours_obs, expected_obs, err_msg=context)
            our_position = divmod(int(np.flatnonzero(step.final_obs[i] == AGENT)[0]), SIZE)
            assert our_position == tuple(references[i].env.agent_pos), context
            assert (bool(step.terminated[i]), bool(step.truncated[i])) == (terminated, truncated), context
            assert float(step.reward[i]) == pytest.approx(reward, abs=1e-6), context
            if terminated or truncated:
                reached_goal = tuple(references[i].env.agent_pos) == GOAL
                outcomes["goal" if reached_goal else "lava" if terminated else "truncated"] += 1
                if reached_goal:
                    goal_rewards.add(round(reward, 6))

    assert all(reference.done for reference in references)
    # The comparison means something only if every rule was exercised, many times.
    assert min(outcomes["goal"], outcomes["lava"], outcomes["truncated"]) >= 20, outcomes
    assert events["subgoal"] >= 50 and events["blocked"] >= 200, events
    assert len(goal_rewards) >= 5, goal_rewards
