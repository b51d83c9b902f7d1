"""The table of actgen's environments: the one place an environment is listed.

Everything that enumerates environments reads this table: the run config's sections and its `env`
field (`actgen.config`), the suites (`actgen.envs.suite.get_suite`), the gymnasium ids
(`actgen.envs`) and the command-line help. It imports only each environment's config module
(pydantic sections, nothing heavy); suites and gymnasium entry points are named as strings and
imported when asked for, so that using the grid world never imports MuJoCo or pymunk.
"""

from __future__ import annotations

from dataclasses import dataclass

from actgen.envs.create.config import CreateConfig
from actgen.envs.gridworld.config import GridworldConfig
from actgen.envs.recommender.config import RecommenderConfig
from actgen.envs.stacking.config import StackingConfig
from actgen.section import Section


@dataclass(frozen=True)
class EnvEntry:
    name: str
    """The env's name: on the command line, in presets' folder names, and its config section's key."""
    config: type[Section]
    """Its config section (`run.<name>`)."""
    suite: str
    """`module:attribute` of its `EnvSuite`."""
    gym_ids: dict[str, str]
    """gymnasium id -> `module:class` entry point."""
    summary: str
    """One line for the command-line help."""


ENVS: dict[str, EnvEntry] = {
    entry.name: entry
    for entry in (
        EnvEntry(
            "gridworld", GridworldConfig, "actgen.envs.gridworld.suite:SUITE",
            {"actgen/Gridworld-v0": "actgen.envs.gridworld.env:GridworldEnv"},
            "macro-actions in a lava grid world (success)",
        ),
        EnvEntry(
            "recommender", RecommenderConfig, "actgen.envs.recommender.suite:SUITE",
            {"actgen/Recommender-v0": "actgen.envs.recommender.env:RecommenderEnv"},
            "10,000 products to recommend (click-through rate)",
        ),
        EnvEntry(
            "create", CreateConfig, "actgen.envs.create.suite:SUITE",
            {
                "actgen/CreatePush-v0": "actgen.envs.create.env:CreatePushEnv",
                "actgen/CreateNavigate-v0": "actgen.envs.create.env:CreateNavigateEnv",
                "actgen/CreateObstacle-v0": "actgen.envs.create.env:CreateObstacleEnv",
                "actgen/CreateSeesaw-v0": "actgen.envs.create.env:CreateSeesawEnv",
            },
            "physics tools placed to move a ball (success)",
        ),
        EnvEntry(
            "stacking", StackingConfig, "actgen.envs.stacking.suite:SUITE",
            {"actgen/Stacking-v0": "actgen.envs.stacking.env:StackingEnv"},
            "shapes dropped into a tower (height)",
        ),
    )
}


def env_help() -> str:
    """The environments for a command's help: `name (summary)`, one after the other."""
    return "; ".join(f"{entry.name}: {entry.summary}" for entry in ENVS.values())
