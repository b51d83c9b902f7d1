"""actgen's environments, registered with gymnasium when this package is imported.

    import gymnasium as gym
    import actgen.envs  # registers the ids of actgen.envs.registry
    env = gym.make("actgen/Gridworld-v0")
"""

import gymnasium as gym

from actgen.envs.registry import ENVS

for _entry in ENVS.values():
    for _env_id, _entry_point in _entry.gym_ids.items():
        if _env_id not in gym.registry:
            gym.register(id=_env_id, entry_point=_entry_point)
