"""actgen's environments, registered with gymnasium when this package is imported.

    import gymnasium as gym
    import actgen.envs  # registers the ids below
    env = gym.make("actgen/Gridworld-v0")
"""

import gymnasium as gym

GYM_IDS = {
    "actgen/Gridworld-v0": "actgen.envs.gridworld.env:GridworldEnv",
    "actgen/Recommender-v0": "actgen.envs.recommender.env:RecommenderEnv",
    "actgen/Stacking-v0": "actgen.envs.stacking.env:StackingEnv",
    "actgen/CreatePush-v0": "actgen.envs.create.env:CreatePushEnv",
    "actgen/CreateNavigate-v0": "actgen.envs.create.env:CreateNavigateEnv",
    "actgen/CreateObstacle-v0": "actgen.envs.create.env:CreateObstacleEnv",
    "actgen/CreateSeesaw-v0": "actgen.envs.create.env:CreateSeesawEnv",
}

for _env_id, _entry_point in GYM_IDS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=_entry_point)
