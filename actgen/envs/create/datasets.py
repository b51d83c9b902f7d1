"""CREATE action datasets: a probe ball thrown at each tool, recorded as it meets it (reference §4).

One sample places the tool uniformly in [-0.7, 0.7]² of an empty world (gravity only) and throws a
probe ball (the marker ball: radius 4, mass 10) at it from a uniform start in [-1, 1]², aimed at
the tool's centre. Up to 8 throws are tried, each faster than the last, until one touches the
tool; a start that overlaps the tool is drawn again. A throw lasts 90 physics steps (3 s) and is
sampled every 10 steps; the sample keeps 7 of those 9 states, centred on the first one that saw
contact (the middle 7 of the last throw if none touched).

A state is [tool x, tool y, ball x, ball y, ball vx, ball vy]: positions in [-1, 1] units and the
velocity in those units per second (the original passed the velocity through the position
normaliser, v / 42 - 1; the -1 offset is dropped here). A video frame is the world drawn in
grayscale at `video_resolution`² pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from actgen.datasets import ActionDataset, DatasetCache, Manifest, action_rng, generate
from actgen.envs.create import objects
from actgen.envs.create.catalog import NUM_TOOLS, ToolSpec, tool
from actgen.envs.create.config import CreateDatasetConfig
from actgen.envs.create.render import render
from actgen.envs.create.tools import build_tool
from actgen.envs.create.world import HALF_SIZE, Thing, World, to_normalized, to_world

TOOL_RANGE = 0.7
"""Tools are placed uniformly in [-TOOL_RANGE, TOOL_RANGE]²."""
MAX_THROWS = 8
STEPS_PER_THROW = 90
"""3 x 30 physics steps (`create_play_run_steps` x `play_large_steps`)."""
STEPS_PER_SAMPLE = 10
"""`render_interval`: a state is recorded every this many physics steps."""
SAMPLES_PER_THROW = STEPS_PER_THROW // STEPS_PER_SAMPLE
WINDOW = 7
"""States per sample (`create_play_len`; the paper's text says 10, the code and its embeddings use 7)."""
SPEED_SCALE = 100.0 / 8.0
"""px/s: a throw's mean speed is SPEED_SCALE (1 + SPEED_GROWTH k)(1 + d) for throw k from distance d."""
SPEED_GROWTH = 0.4
SPEED_JITTER = (0.6, 1.4)
"""The speed is the mean times a uniform factor in this range."""
NO_OP_REACH = 0.1 * math.sqrt(8)
"""[-1, 1] units: the probe "touches" the no-op when it passes this close to its position."""
STATE_FEATURES = 6


@dataclass(frozen=True)
class Throw:
    states: np.ndarray
    """float32 [SAMPLES_PER_THROW, STATE_FEATURES]."""
    frames: np.ndarray | None
    """uint8 [SAMPLES_PER_THROW, resolution, resolution], when video was asked for."""
    first_contact: int | None
    """The first sample whose interval saw the probe touch the tool."""


def probe_sample(spec: ToolSpec, rng: np.random.Generator, video_resolution: int | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """One sample of `spec`: float32 states [7, 6], and uint8 frames [7, res, res] if `video_resolution`."""
    tool_point = rng.uniform(-TOOL_RANGE, TOOL_RANGE, size=2)
    for throw in range(MAX_THROWS):
        last = _throw(spec, tool_point, throw, rng, video_resolution)
        if last.first_contact is not None:
            break
    window = contact_window(last.first_contact)
    return last.states[window], None if last.frames is None else last.frames[window]


def contact_window(first_contact: int | None) -> slice:
    """The WINDOW samples of a throw to keep: centred on the first contact, shifted to fit (the middle ones without contact)."""
    start = (SAMPLES_PER_THROW - WINDOW) // 2
    if first_contact is not None:
        start = int(np.clip(first_contact - WINDOW // 2, 0, SAMPLES_PER_THROW - WINDOW))
    return slice(start, start + WINDOW)


def _throw(spec: ToolSpec, tool_point: np.ndarray, throw: int, rng: np.random.Generator, video_resolution: int | None) -> Throw:
    """Throw number `throw` (from 0) of the probe at the tool, from a start that does not overlap it."""
    world = World()
    thing = build_tool(spec, to_world(tool_point))
    if thing is not None:
        world.add(thing)
    while True:
        start = rng.uniform(-1.0, 1.0, size=2)
        probe = objects.ball("probe", to_world(start), color="marker")
        if not world.overlaps(probe):
            break
    world.add(probe)
    offset = tool_point - start
    distance = float(np.hypot(*offset))
    speed = SPEED_SCALE * (1.0 + SPEED_GROWTH * throw) * (1.0 + distance) * rng.uniform(*SPEED_JITTER)
    direction = offset / distance if distance > 0 else np.zeros(2)
    probe.body.velocity = (float(speed * direction[0]), float(speed * direction[1]))
    contacts = [world.watch(probe.shapes[0], shape) for shape in thing.shapes] if thing is not None else []

    states = np.empty((SAMPLES_PER_THROW, STATE_FEATURES), dtype=np.float32)
    frames = np.empty((SAMPLES_PER_THROW, video_resolution, video_resolution), dtype=np.uint8) if video_resolution else None
    first_contact = None
    for sample in range(SAMPLES_PER_THROW):
        if thing is None:
            touched = _passes_no_op(world, probe, tool_point)
        else:
            world.advance(STEPS_PER_SAMPLE)
            touched = any(contact.touched for contact in contacts)
        if touched and first_contact is None:
            first_contact = sample
        body = probe.body
        states[sample] = (*tool_point, *to_normalized(body.position), body.velocity.x / HALF_SIZE, body.velocity.y / HALF_SIZE)
        if frames is not None:
            frames[sample] = render(world, video_resolution, gray=True)
    return Throw(states, frames, first_contact)


def _passes_no_op(world: World, probe: Thing, tool_point: np.ndarray) -> bool:
    """Step the world one sample's worth; whether the probe came within reach of the no-op's position."""
    near = False
    for _ in range(STEPS_PER_SAMPLE):
        world.advance(1)
        near |= math.dist(to_normalized(probe.body.position), tool_point) <= NO_OP_REACH
    return near


def state_samples(action_ids: np.ndarray, samples: int, seed: int) -> np.ndarray:
    """float32 [len(action_ids), samples, 7, 6]: the state datasets of a chunk of tools."""
    return np.array([[states for states, _ in per_tool] for per_tool in _samples(action_ids, samples, seed, None)], dtype=np.float32)


def video_samples(action_ids: np.ndarray, samples: int, seed: int, resolution: int) -> np.ndarray:
    """uint8 [len(action_ids), samples, 7, 1, res, res]: the video datasets of a chunk of tools."""
    return np.array([[frames[:, None] for _, frames in per_tool] for per_tool in _samples(action_ids, samples, seed, resolution)], dtype=np.uint8)


def _samples(action_ids: np.ndarray, samples: int, seed: int, video_resolution: int | None):
    """For each tool, its `samples` samples, drawn from the tool's own random stream."""
    for action_id in action_ids:
        rng = action_rng(seed, int(action_id))
        yield [probe_sample(tool(action_id), rng, video_resolution) for _ in range(samples)]


def state_manifest(config: CreateDatasetConfig, seed: int) -> Manifest:
    return Manifest(
        env="create",
        kind="trajectory",
        num_actions=NUM_TOOLS,
        samples_per_action=config.trajectories_per_action,
        sample_shape=(WINDOW, STATE_FEATURES),
        dtype="float32",
        seed=seed,
        chunk_actions=config.chunk_actions,
    )


def video_manifest(config: CreateDatasetConfig, seed: int) -> Manifest:
    resolution = config.video_resolution
    return Manifest(
        env="create",
        kind="video",
        num_actions=NUM_TOOLS,
        samples_per_action=config.video_trajectories_per_action,
        sample_shape=(WINDOW, 1, resolution, resolution),
        dtype="uint8",
        seed=seed,
        chunk_actions=config.chunk_actions,
        settings={"resolution": resolution},
    )


def generate_state_dataset(config: CreateDatasetConfig, seed: int, directory: Path, progress: bool = True, cache: DatasetCache | None = None) -> ActionDataset:
    chunk = partial(state_samples, samples=config.trajectories_per_action, seed=seed)
    return generate(directory, state_manifest(config, seed), chunk, workers=config.workers, progress=progress, cache=cache)


def generate_video_dataset(config: CreateDatasetConfig, seed: int, directory: Path, progress: bool = True, cache: DatasetCache | None = None) -> ActionDataset:
    chunk = partial(video_samples, samples=config.video_trajectories_per_action, seed=seed, resolution=config.video_resolution)
    return generate(directory, video_manifest(config, seed), chunk, workers=config.workers, progress=progress, cache=cache)
