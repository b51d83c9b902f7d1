"""The run configuration: presets, `key=value` overrides, and the one-line errors of bad input."""

from __future__ import annotations

import pytest

from actgen import config as config_module
from actgen.config import RunConfig, load_config, load_saved_config, preset_changes, preset_names
from actgen.errors import UserError


@pytest.mark.parametrize("preset", ["smoke", "local", "paper"])
def test_every_grid_preset_loads(preset):
    run = load_config("gridworld", preset)
    assert (run.env, run.preset) == ("gridworld", preset)
    assert run.env_section() is run.gridworld


def test_grid_presets_are_listed_and_the_paper_preset_overrides_the_defaults():
    assert preset_names("gridworld") == ["local", "paper", "smoke"]
    paper, default = load_config("gridworld", "paper"), RunConfig(env="gridworld", preset="none")
    assert (paper.seed, paper.actor.actors, paper.actor.envs_per_actor) == (31, 4, 8)
    assert (default.seed, default.actor.actors) == (1, 2)


def test_overrides_of_every_kind_are_parsed_and_typed():
    run = load_config(
        "gridworld",
        "smoke",
        [
            "ppo.lr=3e-4",
            "gridworld.dataset.trajectories_per_action=16",
            "ppo.normalize_rewards=false",
            'bus.listen=["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447"]',
            "embedding.method=vae",
            "embedding.device = cpu",
            "gridworld.split=random",
        ],
    )
    assert run.ppo.lr == 3e-4 and isinstance(run.ppo.lr, float)
    assert run.gridworld.dataset.trajectories_per_action == 16
    assert run.ppo.normalize_rewards is False
    assert run.bus.listen == ["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert (run.embedding.method, run.embedding.device, run.gridworld.split) == ("vae", "cpu", "random")
    assert run.gridworld.dataset.grid_size == 80  # untouched siblings keep their defaults


def test_later_overrides_win_and_the_seed_argument_beats_the_preset():
    run = load_config("gridworld", "paper", ["ppo.lr=1e-2", "ppo.lr=2e-2"], seed=5)
    assert run.ppo.lr == 2e-2 and run.seed == 5
    assert load_config("gridworld", "paper", ["seed=7"]).seed == 7


def test_integers_are_accepted_where_floats_are_expected():
    assert load_config("gridworld", "smoke", ["ppo.lr=1"]).ppo.lr == 1.0


@pytest.mark.parametrize(
    "env, preset, overrides, message",
    [
        ("gridworld", "smoke", ["ppo.lrr=3e-4"], "unknown key ppo.lrr; did you mean ppo.lr?"),
        ("gridworld", "smoke", ["ppoo.lr=3e-4"], "unknown key ppoo; did you mean ppo?"),
        ("gridworld", "smoke", ["gridworld.dataset.grid_sise=9"], "unknown key gridworld.dataset.grid_sise; did you mean gridworld.dataset.grid_size?"),
        ("gridworld", "smoke", ["nosuchsection.lr=1"], "unknown key nosuchsection"),
        ("gridworld", "smoke", ["actor.actors=0"], "actor.actors: Input should be greater than 0 (got 0)"),
        ("gridworld", "smoke", ["ppo.lr=nan"], "ppo.lr: Input should be a finite number (got nan)"),
        ("gridworld", "smoke", ["ppo.gamma=inf"], "ppo.gamma: Input should be a finite number"),
        ("gridworld", "smoke", ["ppo.lr=-1e-3"], "ppo.lr: Input should be greater than 0 (got -0.001)"),
        ("gridworld", "smoke", ["ppo.total_env_steps=0"], "ppo.total_env_steps: Input should be greater than 0"),
        ("gridworld", "smoke", ["seed=-5"], "seed: Input should be greater than or equal to 0 (got -5)"),
        ("gridworld", "smoke", ["sampling.cluster_fraction=0"], "sampling.cluster_fraction: Input should be greater than 0"),
        ("gridworld", "smoke", ["evaluator.final_episodes=0"], "evaluator.final_episodes: Input should be greater than 0"),
        ("gridworld", "smoke", ["ppo.lr=fast"], "ppo.lr: Input should be a valid number"),
        ("gridworld", "smoke", ["ppo.epochs=2.5"], "ppo.epochs: Input should be a valid integer"),
        ("gridworld", "smoke", ["embedding.method=magic"], "embedding.method: Input should be 'hvae', 'vae', 'ground_truth' or 'random'"),
        ("gridworld", "smoke", ["ppo=3"], "ppo: Input should be a valid dictionary"),
        ("gridworld", "paper", ["seed.value=3"], "'seed' is not a section"),
        ("gridworld", "smoke", ["ppo.lr"], "expected key=value"),
        ("gridworld", "smoke", ["=3"], "expected key=value"),
        ("gridworld", "smoke", ["gridworld.dataset.grid_size=300"], "grid_size: Input should be less than or equal to 256"),
        ("gridworld", "smoke", ["gridworld.dataset.grid_size=2"], "grid_size: Input should be greater than or equal to 3"),
        ("gridworld", "smoke", ["gridworld.dataset.chunk_actions=0"], "chunk_actions: Input should be greater than or equal to 1"),
        ("gridworld", "smoke", ["gridworld.dataset.trajectories_per_action=0"], "trajectories_per_action: Input should be greater"),
        ("mujoco-ant", "smoke", [], "unknown env 'mujoco-ant'; choose one of: gridworld"),
        ("gridworld", "huge", [], "unknown preset 'huge' for gridworld; choose one of: local, paper, smoke"),
    ],
)
def test_bad_input_is_one_line_user_error(env, preset, overrides, message):
    with pytest.raises(UserError) as error:
        load_config(env, preset, overrides)
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_an_env_without_presets_yet_is_a_user_error(monkeypatch):
    monkeypatch.setattr(config_module, "ENVS", (*config_module.ENVS, "newenv"))
    assert preset_names("newenv") == []
    with pytest.raises(UserError, match=r"unknown preset 'smoke' for newenv; choose one of: \(none yet\)"):
        load_config("newenv", "smoke")


def test_saved_config_round_trips(tmp_path):
    run = load_config("gridworld", "local", ["ppo.lr=3e-4", "bus.listen=[]"], seed=3)
    path = tmp_path / "config.json"
    path.write_text(run.to_json())
    assert load_saved_config(path) == run


@pytest.mark.parametrize("content, message", [(None, "no config at"), ("{ nope", "cannot read config"), ('{"env": "gridworld"}', "preset")])
def test_a_bad_saved_config_is_a_user_error(tmp_path, content, message):
    path = tmp_path / "config.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(UserError, match=message):
        load_saved_config(path)


def test_assignment_is_validated_too():
    run = load_config("gridworld", "smoke")
    with pytest.raises(ValueError):
        run.ppo.lr = "fast"


@pytest.mark.parametrize(
    "env, preset, overrides, method",
    [
        ("gridworld", "smoke", [], "hvae-utility"),
        # the input is named where it is not the paper's (one-hot cells), whatever the preset;
        # the local preset's uniform sets are its own setting, no ablation
        ("gridworld", "local", [], "hvae-xy-utility"),
        ("gridworld", "local", ["gridworld.encoding=moves"], "hvae-moves-utility"),
        ("gridworld", "local", ["gridworld.encoding=onehot"], "hvae-utility"),
        ("gridworld", "smoke", ["gridworld.encoding=xy", "sampling.mode=fixed", "ppo.entropy_coef=0"], "hvae-xy-utility-fixed-no-entropy"),
        ("gridworld", "smoke", ["embedding.method=vae", "policy.kind=distance"], "vae-distance"),
        ("gridworld", "smoke", ["embedding.method=random", "gridworld.encoding=xy", "policy.kind=nearest"], "random-nearest"),
        ("gridworld", "smoke", ["policy.kind=nearest", "policy.point_entropy=sum"], "hvae-nearest-entropy-sum"),
        ("gridworld", "smoke", ["policy.point_entropy=sum"], "hvae-utility"),
        ("recommender", "local", ["embedding.method=ground_truth"], "ground-truth-utility"),
    ],
)
def test_the_method_names_the_representation_its_input_the_policy_and_the_ablations_of_the_preset(env, preset, overrides, method):
    assert load_config(env, preset, overrides).method == method


def test_preset_changes_name_what_a_run_computes_differently_from_its_preset():
    assert preset_changes(load_config("gridworld", "local", seed=7)) == []
    overridden = load_config("gridworld", "local", [
        "embedding.epochs=8", "embedding.torch_threads=1", "bus.lease_ms=5000",  # one changes what is computed
        "embedding.method=vae", "gridworld.encoding=moves", "sampling.mode=clusters",  # the method names these
        "gridworld.xy_cells_per_unit=2",
    ])
    assert preset_changes(overridden) == ["embedding.epochs=8", "gridworld.xy_cells_per_unit=2.0"]
