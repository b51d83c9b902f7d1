"""Grid-world dynamics in numpy, vectorised over many grids (spec gridworld.md).

A 9x9 grid with border walls, the agent starting at (1, 1) and the goal at (7, 7); one lava river,
vertical or horizontal at index 3, 4 or 5, crosses the interior except for one opening, which is
a sub-goal. An action is one of 1024 macro-actions: five cardinal moves executed one by one.
Coordinates are (x, y) with x to the east and y to the south, as in minigrid.
"""

from __future__ import annotations

import numpy as np

SIZE = 9
START = (1, 1)
GOAL = (7, 7)
RIVER_INDICES = (3, 4, 5)
MOVES_PER_ACTION = 5
NUM_ACTIONS = 4**MOVES_PER_ACTION
DEFAULT_MAX_STEPS = 50
SUBGOAL_REWARD = 0.1

# Object-type codes of minigrid (sub-goal: the reference implementation's extra type).
EMPTY, WALL, GOAL_CODE, LAVA, AGENT, SUBGOAL = 1, 2, 8, 9, 10, 11

# Direction codes of minigrid: 0 east (+x), 1 south (+y), 2 west (-x), 3 north (-y).
DIRECTION_DELTAS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.int64)


def macro_moves(action_ids: np.ndarray) -> np.ndarray:
    """The five direction codes of each macro-action: move j is base-4 digit j (least significant first)."""
    action_ids = np.asarray(action_ids, dtype=np.int64)
    return (action_ids[..., None] // 4 ** np.arange(MOVES_PER_ACTION)) % 4


def macro_action_id(moves: list[int] | np.ndarray) -> int:
    """The id of the macro-action made of these five direction codes."""
    return int(np.dot(np.asarray(moves, dtype=np.int64), 4 ** np.arange(MOVES_PER_ACTION)))


class GridDynamics:
    """The state of `num_envs` grids and the rules that move their agents."""

    def __init__(self, num_envs: int, max_steps: int = DEFAULT_MAX_STEPS):
        self.num_envs = num_envs
        self.max_steps = max_steps
        self.codes = np.full((num_envs, SIZE, SIZE), EMPTY, dtype=np.uint8)
        """Object-type codes without the agent, indexed [env, x, y]."""
        self.position = np.zeros((num_envs, 2), dtype=np.int64)
        self.steps = np.zeros(num_envs, dtype=np.int64)
        self.subgoal_reached = np.zeros(num_envs, dtype=bool)
        self.success = np.zeros(num_envs, dtype=bool)
        self.vertical = np.zeros(num_envs, dtype=bool)
        """Each grid's layout: whether its river is vertical, the river's index and its opening."""
        self.river = np.zeros(num_envs, dtype=np.int64)
        self.opening = np.zeros(num_envs, dtype=np.int64)

    def reset(self, mask: np.ndarray, rng: np.random.Generator) -> None:
        """Draw a new layout (orientation, river index, opening) for the grids where `mask` is true."""
        count = int(mask.sum())
        vertical = rng.random(count) < 0.5
        river = rng.choice(RIVER_INDICES, size=count)
        opening = rng.integers(1, SIZE - 1, size=count)
        self.set_layout(mask, vertical, river, opening)

    def set_layout(self, mask: np.ndarray, vertical: np.ndarray, river: np.ndarray, opening: np.ndarray) -> None:
        """Lay out the grids where `mask` is true: a river at `river`, open at `opening` along it."""
        codes = np.full((int(mask.sum()), SIZE, SIZE), EMPTY, dtype=np.uint8)
        codes[:, 0, :] = codes[:, -1, :] = codes[:, :, 0] = codes[:, :, -1] = WALL
        codes[:, GOAL[0], GOAL[1]] = GOAL_CODE
        for k, (is_vertical, index, gap) in enumerate(zip(vertical, river, opening)):
            if is_vertical:
                codes[k, index, 1 : SIZE - 1] = LAVA
                codes[k, index, gap] = SUBGOAL
            else:
                codes[k, 1 : SIZE - 1, index] = LAVA
                codes[k, gap, index] = SUBGOAL
        self.codes[mask] = codes
        self.vertical[mask], self.river[mask], self.opening[mask] = vertical, river, opening
        self.position[mask] = START
        self.steps[mask] = 0
        self.subgoal_reached[mask] = False
        self.success[mask] = False

    def act(self, action_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Execute one macro-action per grid: (reward, terminated, truncated).

        Moves run one at a time; a move into a wall leaves the agent in place; entering lava or
        the goal ends the episode and the remaining moves are skipped.
        """
        moves = macro_moves(action_ids)
        rows = np.arange(self.num_envs)
        reward = np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        for j in range(MOVES_PER_ACTION):
            active = ~terminated & (self.steps < self.max_steps)
            target = self.position + DIRECTION_DELTAS[moves[:, j]]
            kind = self.codes[rows, target[:, 0], target[:, 1]]
            enter = active & (kind != WALL)
            self.position[enter] = target[enter]
            self.steps[active] += 1
            at_goal = enter & (kind == GOAL_CODE)
            reward[at_goal] += 1.0 - 0.9 * (self.steps[at_goal] / self.max_steps)
            self.success |= at_goal
            first_subgoal = enter & (kind == SUBGOAL) & ~self.subgoal_reached
            reward[first_subgoal] += SUBGOAL_REWARD
            self.subgoal_reached |= first_subgoal
            terminated |= enter & ((kind == LAVA) | (kind == GOAL_CODE))
        truncated = ~terminated & (self.steps >= self.max_steps)
        return reward, terminated, truncated

    def observe(self) -> np.ndarray:
        """The 81 object-type codes of each grid with the agent drawn in, flattened x-major: uint8 [N, 81]."""
        grid = self.codes.copy()
        grid[np.arange(self.num_envs), self.position[:, 0], self.position[:, 1]] = AGENT
        return grid.reshape(self.num_envs, SIZE * SIZE)


COLOURS = {
    EMPTY: (24, 24, 24),
    WALL: (110, 110, 110),
    GOAL_CODE: (40, 200, 70),
    LAVA: (240, 110, 20),
    AGENT: (220, 40, 40),
    SUBGOAL: (150, 120, 220),
}


def render(observation: np.ndarray, cell_pixels: int = 16) -> np.ndarray:
    """An RGB image of one observation (81 codes): uint8 [9 * cell, 9 * cell, 3], north up."""
    palette = np.zeros((256, 3), dtype=np.uint8)
    for code, colour in COLOURS.items():
        palette[code] = colour
    grid = np.asarray(observation, dtype=np.uint8).reshape(SIZE, SIZE).T  # rows are y, columns x
    image = palette[grid]
    return np.repeat(np.repeat(image, cell_pixels, axis=0), cell_pixels, axis=1)
