"""The converted level files say what the original definitions say (reference JSON in tests/create/reference)."""

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from actgen.envs.create.levels import (
    LEVELS,
    Floor,
    Level,
    Ramp,
    SeeSaw,
    Wall,
    build_scene,
    load_level,
)
from actgen.envs.create.world import to_world
from actgen.errors import UserError

REFERENCE = Path(__file__).parent / "reference"
CONSTANTS = {"OFFSET": 0.11, "DEF_NOISE": 0.05, "MID_NOISE": 0.1, "HIGH_NOISE": 0.2, "LARGE_NOISE": 0.5}
"""The names the original's level expressions use (reference §3.1)."""
DEFAULT_LENGTHS = {"medium_floor": 16.0, "floor": 16.0, "wall": 16.0}
ORIGINAL_DEFAULT_STEPS = 30


def evaluate(value):
    """A level value: numbers stay, strings are the original's small expressions (uniform(a, b) -> (a, b))."""
    if not isinstance(value, str):
        return value
    return _node(ast.parse(value, mode="eval").body)


def _node(node):
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.List):
        return [_node(item) for item in node.elts]
    if isinstance(node, ast.Name):
        return CONSTANTS[node.id]
    if isinstance(node, ast.Attribute) and node.attr == "pi":
        return math.pi
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_node(node.operand)
    if isinstance(node, ast.Call) and node.func.id == "uniform":
        return tuple(_node(arg) for arg in node.args)
    operations = {ast.Add: float.__add__, ast.Sub: float.__sub__, ast.Mult: float.__mul__, ast.Div: float.__truediv__}
    return operations[type(node.op)](float(_node(node.left)), float(_node(node.right)))


def reference(name):
    return json.loads((REFERENCE / f"{name}.json").read_text())


def scenery_pairs(name):
    """(reference object, ours) for every object but the marker, in order; our boundary walls left out."""
    ours = [item for item in load_level(name).scenery if getattr(item, "color", None) != "boundary"]
    theirs = [item for item in reference(name)["env"] if item["name"] != "marker_ball"]
    assert len(ours) == len(theirs)
    return list(zip(theirs, ours))


@pytest.mark.parametrize("name", LEVELS)
def test_target_goal_and_marker_positions(name):
    level, original = load_level(name), reference(name)
    np.testing.assert_allclose(level.target.position, evaluate(original["target"]), atol=1e-12)
    np.testing.assert_allclose(level.goal.position, evaluate(original["goal"]), atol=1e-12)
    markers = [item for item in original["env"] if item["name"] == "marker_ball"]
    assert (level.marker is not None) == (original.get("lvl_type") == "marker") == bool(markers)
    if markers:
        np.testing.assert_allclose(level.marker.position, evaluate(markers[0]["pos"]), atol=1e-12)


@pytest.mark.parametrize("name", LEVELS)
def test_scenery_objects(name):
    for theirs, ours in scenery_pairs(name):
        np.testing.assert_allclose(ours.position, evaluate(theirs["pos"]), atol=1e-12)
        kind = {"medium_floor": "floor"}.get(theirs["name"], theirs["name"])
        assert ours.kind == kind
        if isinstance(ours, (Floor, Wall, Ramp)):
            assert ours.length == theirs.get("length", DEFAULT_LENGTHS.get(theirs["name"]))
            assert ours.thickness == theirs.get("thickness", 2.0)
            assert ours.friction == theirs.get("friction", 1.0)
        if isinstance(ours, Ramp):
            assert math.isclose(math.radians(ours.angle_deg), evaluate(theirs["angle"]))
        for field in ("mass", "radius", "size", "elasticity", "on_left", "ball_mass"):
            if field in theirs:
                assert getattr(ours, field) == theirs[field], field
        if isinstance(ours, SeeSaw):
            assert ours.max_angle_deg == 30.0  # the original see-saw's default limit


@pytest.mark.parametrize("name", LEVELS)
def test_noise_groups(name):
    level, original = load_level(name), reference(name)
    pairs = scenery_pairs(name)
    for key, expression in original.get("rnd", {}).items():
        if key.startswith("_"):
            continue
        low, high = zip(*[axis if isinstance(axis, tuple) else (axis, axis) for axis in evaluate(expression)])
        for member in key.split(","):
            if member == "target":
                group = level.target.noise
            elif member == "goal":
                group = level.goal.noise
            elif member.startswith("marker_ball"):
                group = level.marker.noise
            else:
                object_name, _, object_id = member.partition(":")
                matches = [ours for theirs, ours in pairs if theirs["name"] == object_name and str(theirs.get("id", 0)) == (object_id or "0")]
                assert matches, member
                group = matches[0].noise
            assert level.noise[group].low == low and level.noise[group].high == high, member


@pytest.mark.parametrize("name", LEVELS)
def test_settings_walls_and_subgoals(name):
    level, original = load_level(name), reference(name)
    assert level.max_steps == original.get("max_num_steps", ORIGINAL_DEFAULT_STEPS) + 1
    assert level.target_reward == original.get("target_reward", 1.0)
    assert level.marker_must_hit == original.get("marker_must_hit", False)
    boundary = [item for item in level.scenery if getattr(item, "color", None) == "boundary"]
    assert len(boundary) == (3 if original.get("place_walls") else 0)
    assert [list(p) for p in level.target_subgoals] == [evaluate(p) for p in original.get("target_sec_goals", [])]
    assert [list(p) for p in level.marker_subgoals] == [evaluate(p) for p in original.get("marker_sec_goals", [])]


def test_noise_moves_a_group_together_and_stays_in_its_range():
    level = load_level("push")
    for seed in range(20):
        scene = build_scene(level, np.random.default_rng(seed))
        target = np.asarray(scene.target.body.position)
        floor = np.asarray(scene.world.things[0].position)
        nominal = np.asarray(to_world(level.target.position)) - np.asarray(to_world(level.scenery[0].position))
        np.testing.assert_allclose(target - floor, nominal, atol=1e-9)  # the target and its floor share one offset
        offset = np.asarray(scene.goal.position) - np.asarray(to_world(level.goal.position))
        assert np.all(np.abs(offset) <= 0.2 * 42 + 1e-9)


def test_bad_levels_are_rejected():
    windy = {"name": "x", "max_steps": 3, "target": {"position": [0, 0], "noise": "wind"}, "goal": {"position": [0, 0]}, "scenery": []}
    with pytest.raises(ValidationError, match="unknown noise groups"):
        Level.model_validate(windy)
    pink_floor = {"kind": "floor", "position": [0, 0], "length": 5, "color": "pink"}
    with pytest.raises(ValidationError, match="unknown colour"):
        Level.model_validate({**windy, "target": {"position": [0, 0]}, "scenery": [pink_floor]})
    with pytest.raises(ValidationError):
        Level.model_validate({**reference("push"), "max_steps": 3})  # the original's format is not ours
    with pytest.raises(UserError, match="unknown CREATE level"):
        load_level("basket")
