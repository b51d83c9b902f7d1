"""What a trained CREATE policy does: its tools, its placements and how its episodes end.

    python benchmarks/create_behaviour.py runs/push-s1
    python benchmarks/create_behaviour.py runs/push-s1 --episodes 200 --split train --deterministic

Plays `--episodes` episodes of the run's level with its best validated weights (`--weights
latest` for the learner's last), each with a set of the split's tools drawn as the evaluator
draws them (the no-op in slot 0), and prints:
  success, steps and return per episode;
  the shares of all steps that chose the no-op, that placed a tool, and that were blocked (a
  placement within 0.3 of an earlier tool or onto something: nothing placed, -0.01);
  how the episodes ended: the goal hit, the step limit, or the scene at rest (or the ball out);
  the mean and spread of the placements that were tried;
  per tool type, its share of the split's tools (what the sets offer) and of the tools tried in
  all episodes and in the successful ones.
Only the training and validation tools can be played: the test tools never steer a choice.
Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import torch

from actgen.envs.action_sets import UniformSets
from actgen.envs.create.catalog import NO_OP_ID, tool
from actgen.envs.create.env import CreateEnv
from actgen.trained import TrainedPolicy, load_policy

SPLITS = ("train", "val")


@dataclass
class Tally:
    episodes: int = 0
    successes: int = 0
    steps: int = 0
    returns: float = 0.0
    no_ops: int = 0
    placed: int = 0
    blocked: int = 0
    positions: list[np.ndarray] = field(default_factory=list)
    types: Counter = field(default_factory=Counter)
    types_in_successes: Counter = field(default_factory=Counter)
    ends: Counter = field(default_factory=Counter)


def play(trained: TrainedPolicy, env: CreateEnv, seed: int, deterministic: bool, tally: Tally) -> None:
    """One episode, its steps added to `tally`."""
    observation, info = env.reset(seed=seed)
    tried: list[str] = []
    done = False
    while not done:
        index, position = trained.act(observation, action_ids=info["action_set"], deterministic=deterministic)
        if index == 0:
            tally.no_ops += 1
        else:
            tried.append(tool(int(info["action_set"][index])).type)
            tally.positions.append(position)
        observation, reward, terminated, truncated, info = env.step({"index": index, "position": position})
        tally.placed += info["placed"]
        tally.blocked += info["blocked"]
        tally.steps += 1
        tally.returns += reward
        done = terminated or truncated
    tally.episodes += 1
    tally.types.update(tried)
    tally.ends["the goal hit" if info["score"] else "the step limit" if truncated else "the scene stopped or the ball out"] += 1
    if info["score"]:
        tally.successes += 1
        tally.types_in_successes.update(tried)


def shares(counts: Counter) -> str:
    total = sum(counts.values()) or 1
    return ", ".join(f"{name} {count / total:.2f}" for name, count in counts.most_common())


def report(tally: Tally, offered: Counter) -> None:
    steps = tally.steps or 1
    print(f"success {tally.successes / tally.episodes:.3f} ({tally.successes} of {tally.episodes}), "
          f"{tally.steps / tally.episodes:.1f} steps and return {tally.returns / tally.episodes:.2f} an episode")
    print(f"episodes ended by: {shares(tally.ends)}")
    print(f"steps: no-op {tally.no_ops / steps:.3f}, placed {tally.placed / steps:.3f}, blocked {tally.blocked / steps:.3f}")
    if tally.positions:
        positions = np.array(tally.positions)
        print(f"placements tried: mean x {positions[:, 0].mean():+.2f} y {positions[:, 1].mean():+.2f}, "
              f"sd x {positions[:, 0].std():.2f} y {positions[:, 1].std():.2f} (uniform on [-1, 1]: 0.58)")
    print(f"tool types offered (the split's): {shares(offered)}")
    print(f"tool types tried: {shares(tally.types)}")
    print(f"in successful episodes: {shares(tally.types_in_successes)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="a CREATE run directory")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--split", choices=SPLITS, default="val", help="whose tools make the sets")
    parser.add_argument("--weights", choices=("best", "latest"), default="best")
    parser.add_argument("--deterministic", action="store_true", help="the most likely tool and the placement's mean, not draws")
    parser.add_argument("--seed", type=int, default=0, help="seeds the episodes' layouts, sets and draws")
    args = parser.parse_args()
    torch.set_num_threads(1)
    trained = load_policy(args.run_dir, args.weights, seed=args.seed)
    if trained.config.env != "create":
        parser.error(f"{args.run_dir} is a {trained.config.env} run, not a CREATE one")
    create = trained.config.create
    tools = trained.splits.ids(args.split)
    tools = tools[tools != NO_OP_ID]
    sampler = UniformSets(tools, trained.config.sampling.eval_set_size)
    env = CreateEnv(create.level, sampler, observation=create.observation, frame_stack=create.frame_stack, state_tool_slots=create.state_tool_slots)
    print(f"{args.run_dir}: {create.level}, version {trained.version}, {args.split} tools, {args.episodes} episodes"
          f"{', deterministic' if args.deterministic else ''}")
    tally = Tally()
    for episode in range(args.episodes):
        play(trained, env, args.seed + episode, args.deterministic, tally)
    report(tally, Counter(tool(int(tool_id)).type for tool_id in tools))


if __name__ == "__main__":
    main()
