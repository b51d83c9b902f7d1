"""Save PNG pictures of the CREATE levels: `python scripts/create_render_levels.py --out DIR`.

For each level: `<level>.png`, the scene at the start of an episode, and `<level>-episode.png`,
the frames of one episode in reading order (one per agent step), with the tools a scripted player
places (Seesaw has no script: random tools of the default set, at random places).
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np
from PIL import Image

from actgen.envs.create.env import CreateEnv
from actgen.envs.create.levels import LEVELS
from actgen.envs.create.render import render
from actgen.envs.create.scripted import SCRIPTS, play, scripted_env
from actgen.fileio import atomic_write, ensure_writable_dir

FRAMES_PER_ROW = 6
MAX_FRAMES = 24


def episode_frames(level: str, seed: int, size: int) -> list[np.ndarray]:
    """RGB frames of one episode: the start, then one per agent step."""
    frames = []
    if level in SCRIPTS:
        env = scripted_env(level, observation="state")
        env.reset(seed=seed)
        frames.append(render(env.game.scene.world, size))
        play(env, SCRIPTS[level](), seed, on_step=lambda env: frames.append(render(env.game.scene.world, size)))
        return frames
    env = CreateEnv(level, observation="state")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    frames.append(render(env.game.scene.world, size))
    while True:
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        frames.append(render(env.game.scene.world, size))
        if terminated or truncated:
            return frames


def contact_sheet(frames: list[np.ndarray]) -> np.ndarray:
    """The frames in rows of FRAMES_PER_ROW, the last row padded with gray, separated by 1 px lines."""
    blank = np.full_like(frames[0], 160)
    padded = frames + [blank] * (-len(frames) % FRAMES_PER_ROW)
    framed = [np.pad(frame, ((0, 1), (0, 1), (0, 0))) for frame in padded]
    rows = [np.concatenate(framed[i : i + FRAMES_PER_ROW], axis=1) for i in range(0, len(framed), FRAMES_PER_ROW)]
    return np.concatenate(rows, axis=0)


def save_png(path: Path, image: np.ndarray) -> None:
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    atomic_write(path, lambda stream: stream.write(buffer.getvalue()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python scripts/create_render_levels.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="directory for the PNG files (created if needed)")
    parser.add_argument("--size", type=int, default=252, help="pixels on a side (84 is the observation's size; default 252)")
    parser.add_argument("--seed", type=int, default=0, help="the episode seed (default 0)")
    args = parser.parse_args(argv)
    out = ensure_writable_dir(args.out)
    for level in LEVELS:
        frames = episode_frames(level, args.seed, args.size)[:MAX_FRAMES]
        save_png(out / f"{level}.png", frames[0])
        save_png(out / f"{level}-episode.png", contact_sheet(frames))
        print(f"{out / level}.png, {out / level}-episode.png ({len(frames) - 1} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
