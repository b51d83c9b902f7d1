"""Typed run configuration and named presets.

A run's configuration is a `RunConfig`. Its defaults are the paper's settings; a preset file
(`actgen/presets/<env>/<preset>.toml`) overrides some of them for a scale (`smoke`: a test,
`local`: a 2-core laptop in about 30 minutes, `paper`: the paper's scale), and `--set key=value`
overrides any single field (`--set ppo.lr=3e-4`). The resolved configuration is saved with the run.
"""

from __future__ import annotations

import difflib
import functools
import json
import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, ValidationError, create_model, model_validator

from actgen.envs.registry import ENVS
from actgen.errors import UserError
from actgen.section import Section

PRESETS = ("smoke", "local", "paper")
EMBEDDER_INPUT_FIELDS = ("encoding", "embedding_input")
"""Fields of env sections that choose what a learned embedder reads (the grid world's cell
encoding, CREATE's states or videos): a value other than the paper's (the default) is named in the
method, whatever the preset, so that an easier input is never shown under the paper's name."""

Fraction = Annotated[float, Field(ge=0, le=1)]
"""A float from 0 to 1, both included."""


class EmbeddingConfig(Section):
    """The action embedder (paper §3.2; reference §1)."""

    method: Literal["hvae", "vae", "ground_truth", "random"] = "hvae"
    """A learned embedder (`hvae`, `vae`), the env's given features (`ground_truth`), or a seeded
    Gaussian vector of `action_dim` per action (`random`: a floor that no representation should
    fall below)."""
    action_dim: PositiveInt = 16
    """Size of the action latent c (the embedding the policy sees), and of random embeddings."""
    instance_dim: PositiveInt = 16
    """Size of the per-sample latent z."""
    encoder: Literal["lstm", "mlp"] = "lstm"
    """The trajectory encoder: the reference's two-layer bidirectional LSTM over the steps, or an
    MLP over the whole trajectory, its steps side by side (beyond the reference: fixed-length
    trajectories, which every env's datasets are, at a fraction of the LSTM's cost on a CPU;
    docs/gridworld.md measures it)."""
    decoder: Literal["lstm", "mlp"] = "lstm"
    """The trajectory decoder: the reference's LSTM cell, stepping from the real first step on its
    own predictions, or an MLP from the first step and the latents to all the later steps at once
    (beyond the reference, for fixed-length trajectories; a fraction of the LSTM's cost on a CPU;
    docs/gridworld.md measures it). Samples of one step (pictures) always get an MLP."""
    encoder_dim: PositiveInt = 64
    """Hidden size of the trajectory encoder (each direction of the LSTM's)."""
    hidden_dim: PositiveInt = 64
    """Width of the instance networks and the decoder."""
    statistic_dim: PositiveInt = 128
    """Width of the statistic network q(c | D)."""
    epochs: PositiveInt = 10_000
    batch_actions: PositiveInt = 128
    samples_per_action: PositiveInt = 672
    """Samples S drawn (without replacement) from an action's dataset per training item."""
    lr: PositiveFloat = 1e-3
    latent_batch_norm: bool = False
    """End q(c | D), q(z | x, c) and p(z | c) with a batch norm over all their outputs, as the
    reference does (`actgen.embedding.networks.GlobalBatchNorm`); docs/gridworld.md, "The
    paper's input", measures it."""
    decoder_predicts_change: bool = False
    """The trajectory decoder predicts each step as the step before plus a change it outputs
    (for Gaussian inputs that are states, such as the grid world's raw cells), not the step itself."""
    kl_warmup_batches: NonNegativeInt = 0
    """The KL terms' weight β rises linearly from 0 to 1 over this many batches (0: β = 1 from
    the start), so that the latents cost little while the decoder learns to read them (a decoder
    that learns to do without them first leaves them unused: posterior collapse)."""
    optimizer: Literal["radam", "adam"] = "radam"
    """RAdam (the reference's) damps its first steps while its variance estimate warms up (at step
    256 of a run, a step is still about a third of lr); Adam takes whole steps from the start."""
    grad_clamp: PositiveFloat = 0.5
    """Gradients are clamped elementwise to [-grad_clamp, grad_clamp]."""
    ema_decay: Annotated[float, Field(ge=0, lt=1)] = 0.0
    """The embeddings come from an exponential moving average of the weights, updated every
    batch with this decay (0: from the last weights); it smooths out the last batches' noise."""
    checkpoint_every: PositiveInt = 100
    """Epochs between checkpoints of the embedder's training (it resumes from the last one)."""
    clusters: PositiveInt = 10
    """k of the equal-size k-means over the training embeddings."""
    device: str = "auto"
    torch_threads: PositiveInt = 2

    @property
    def learned(self) -> bool:
        """Whether an embedder is trained on the action datasets (rather than the vectors given)."""
        return self.method in ("hvae", "vae")


class PolicyConfig(Section):
    """The policy (paper Eq. 2; reference §3) and its baselines (paper §5.1; reference §3.4)."""

    kind: Literal["utility", "nearest", "distance"] = "utility"
    """`utility`: a softmax over the available actions' utilities f(s, c) (the paper's method).
    `nearest`: a Gaussian point in embedding space; the available action nearest to it is taken.
    `distance`: a softmax over the available actions of minus the squared distance between a point
    in embedding space and their embeddings. See `actgen.policy.baselines`."""
    point_entropy: Literal["mean", "sum"] = "mean"
    """`nearest`: the point's entropy in the bonus, the mean of its dimensions' (the reference's
    CREATE setting) or their sum (its grid setting). With the sum the spread sits at its bound,
    the box's half-width; grid world validation success 0.410 with the mean against 0.378 with
    the sum (seed 1, 1,000 episodes each; docs/gridworld.md, "Baselines on the preset")."""
    hidden_dim: PositiveInt = 64
    action_proj_dim: PositiveInt = 64
    param_entropy_coef: NonNegativeFloat = 0.1
    """Weight of the continuous parameters' entropy within the policy's entropy (reference §3.3)."""
    standardize_embeddings: bool = True
    """Give the policy embeddings shifted and scaled to zero mean and unit variance per dimension,
    with statistics of the training actions only (the paper's code feeds them raw)."""
    image_trunk: Literal["shared", "separate"] = "shared"
    """For image observations: one convolutional encoder for the actor and the critic (the
    reference's CNNBase), or one each."""
    params_given_choice: bool = False
    """Draw the continuous parameters after the choice, from the state and the chosen action's
    embedding (beyond the paper, whose placement sees the state only; utility policy, in envs
    whose `ActionHead.params_may_depend_on_choice`)."""
    observation_encoding: Literal["raw", "onehot"] = "raw"
    """How a vector observation enters the state encoder: as it is, or, for observations of small
    integer codes (the grid world's object types), each element as a one-hot over the codes 0 to
    the space's high. `ppo.normalize_observations` then applies to the encoded vector."""


class PPOConfig(Section):
    """PPO and its schedule (reference §4)."""

    lr: PositiveFloat = 1e-3
    adam_eps: PositiveFloat = 1e-5
    lr_final_fraction: Fraction = 0.1
    """The learning rate decays linearly to lr * lr_final_fraction over lr_env_steps."""
    lr_env_steps: PositiveInt = 40_000_000
    total_env_steps: PositiveInt = 40_000_000
    rollout_steps: PositiveInt = 512
    gamma: Fraction = 0.99
    gae_lambda: Fraction = 0.95
    bootstrap_truncation: bool = True
    """Where the time limit truncates an episode, its return is completed with the critic's value of
    the last observation. False ends the return there, as a termination does (the reference's
    `use_proper_time_limits` False): running out of time then earns nothing."""
    clip: PositiveFloat = 0.1
    value_clip: PositiveFloat = 0.1
    epochs: PositiveInt = 4
    minibatches: PositiveInt = 4
    value_coef: NonNegativeFloat = 0.5
    entropy_coef: NonNegativeFloat = 0.05
    max_grad_norm: PositiveFloat = 0.5
    normalize_advantages: bool = True
    normalize_observations: bool = True
    normalize_rewards: bool = True
    device: str = "auto"


class SamplingConfig(Section):
    """Which actions are available in each training episode (paper Eq. 6-7)."""

    mode: Literal["clusters", "uniform", "fixed"] = "clusters"
    set_size: PositiveInt = 50
    eval_set_size: PositiveInt = 50
    cluster_fraction: Annotated[float, Field(gt=0, le=1)] = 0.5
    """Fraction of the k clusters an episode's set is drawn from."""
    fixed_set_size: NonNegativeInt = 0
    """Under `mode = "fixed"`, how many training actions the fixed set holds: a seeded random
    subset, the same in every run (`actgen.envs.action_sets.fixed_training_ids`); 0: the whole
    training split. The reference's recommender used 2,000 of its 5,000 training products."""


class ActorConfig(Section):
    actors: PositiveInt = 2
    envs_per_actor: PositiveInt = 16
    frame_every: NonNegativeInt = 256
    """Steps of env 0 between rendered frames sent to the viewer (0: none)."""
    rollouts_ahead: PositiveInt = 2
    """Rollouts an actor may collect ahead of newer weights (`actgen.ppo.rollout.RolloutPacer`):
    2 collects the next rollout while the learner trains on the last one, which the learner then
    trains on one version late; 1 waits for every version (sync mode: always 1)."""
    weights_refetch_seconds: PositiveFloat = 2.0
    """After this long without newer weights, an actor asks the learner's queryable for its
    latest ones, so that a publication it missed (crowded out of its inbox) cannot stall the run."""
    torch_threads: PositiveInt = 1

    @model_validator(mode="before")
    @classmethod
    def _renamed_setting(cls, values: object) -> object:
        """Configs saved before call `rollouts_ahead` `rollouts_per_version`; at 1, its value in
        every preset, the pacing is the same (at 2 it collected two rollouts with every version,
        half of which went stale)."""
        old_name = "rollouts_per_version"
        if isinstance(values, dict) and old_name in values and "rollouts_ahead" not in values:
            values = {**values, "rollouts_ahead": values[old_name]}
            del values[old_name]
        return values


class LearnerConfig(Section):
    max_policy_lag: NonNegativeInt = 2
    """Rollouts collected with weights more than this many versions old are dropped."""
    checkpoint_every: PositiveInt = 10
    """Versions between checkpoints."""
    rollouts_per_update: NonNegativeInt = 0
    """Rollouts in one PPO batch (0: one per live actor, at most `actor.actors`)."""
    sync: bool = False
    """Wait for a rollout of the current version from every live actor: no policy lag."""
    torch_threads: PositiveInt = 1


class EvaluatorConfig(Section):
    every_versions: PositiveInt = 25
    """Versions between validation runs (the best validated version is the one tested)."""
    val_episodes: PositiveInt = 640
    final_episodes: PositiveInt = 5_000
    """Episodes of the final evaluation, on each of test, validation and train."""
    envs: PositiveInt = 32
    deterministic: bool = False
    weights_refetch_seconds: PositiveFloat = 10.0
    """After this long with no weights due, the evaluator asks the learner's queryable whether its
    weights are final, so that a final publication it did not take in cannot leave it waiting."""
    torch_threads: PositiveInt = 1


class BusConfig(Section):
    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = ["tcp/127.0.0.1:0"]
    connect: list[str] = []
    multicast_scouting: bool = False
    lease_ms: PositiveInt = 10_000
    max_message_mib: PositiveFloat | None = None
    """The largest message a session takes in, refused by zenoh's transport before it is assembled.
    None: for a run's services and routers, twice the largest message the run sends
    (`actgen.message_sizes`); for a bare session, the largest that any schema allows. Applies to
    config files too."""
    config_file: str | None = None
    """A zenoh json5 config file (multi-host profiles in deploy/zenoh/); replaces the fields above."""


class RecordConfig(Section):
    """The recorder (every message of the run to MCAP) and the viewer (a live rerun recording)."""

    segment_mb: PositiveFloat = 256.0
    """An MCAP file is finished and the next one started once it holds this much."""
    chunk_kb: PositiveInt = 1024
    """Messages are compressed in chunks of this size; a crash loses at most the open chunk."""
    flush_seconds: PositiveFloat = 10.0
    """The open chunk is written at least this often, so a crash also loses at most this much time."""
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    queue: PositiveInt = 4096
    """Messages the recorder's and the viewer's subscribers hold before the bus waits for them."""
    linger_seconds: NonNegativeFloat = 10.0
    """After a stop on the bus, how long the recorder and the viewer wait for the other services
    to leave (so that they still get their last messages)."""
    rerun_url: str | None = None
    """A running rerun viewer to stream to, such as rerun+http://127.0.0.1:9876/proxy."""
    spawn_viewer: bool = True
    """Start a rerun viewer (on 127.0.0.1) when there is a display and no rerun_url."""
    viewer_port: int = Field(9876, ge=1, le=65535)
    """Where the viewer started by spawn_viewer listens (on 127.0.0.1)."""
    frames_per_second: NonNegativeFloat = 4.0
    """At most this many frames of each actor go into the rerun recording (all are in the MCAP)."""


class SupervisionConfig(Section):
    """How deploy/local.sh keeps a run's service processes alive."""

    max_restarts: NonNegativeInt = 5
    """Restarts of one service allowed within restart_window_seconds; one more and the run fails."""
    restart_window_seconds: PositiveFloat = 600.0
    backoff_seconds: NonNegativeFloat = 1.0
    """Delay before the first restart; it doubles with each further restart within the window."""
    backoff_max_seconds: NonNegativeFloat = 30.0
    restart_hung: bool = True
    """Kill and restart a service whose liveliness token expired (it stopped answering for a whole
    bus.lease_ms) while its process still runs, once the token has stayed away absence_grace_seconds."""
    absence_grace_seconds: NonNegativeFloat = 10.0
    """How long a liveliness token may stay away before its process counts as hung or gone: the
    launcher then kills and restarts the service, and services stop when the launcher's token has
    been away this long. A busy machine can delay a healthy process's keep-alives past a lease;
    its session reconnects and its token comes back within seconds. A hung process's does not."""
    pin_cores: bool = False
    """Give the learner `learner.torch_threads` cores of its own and the other services the rest,
    where there are more cores than that (services/launch/cores.py). It helps only where the
    learner's update is what a run waits for (the grid world's `local` preset turns it on); where
    the actors' envs are (stacking, CREATE) it halves what they get on 2 cores while the
    learner's core idles, so by default the operating system places them."""


class RunSettings(Section):
    """Everything of a run but its environment's section (`RunConfig` adds it)."""

    env: str
    """One of `actgen.envs.registry.ENVS`; the run's config holds that env's section only."""
    preset: str
    seed: NonNegativeInt = 1
    """Seeds every random generator of the run (numpy takes no negative seeds)."""

    embedding: EmbeddingConfig = EmbeddingConfig()
    policy: PolicyConfig = PolicyConfig()
    ppo: PPOConfig = PPOConfig()
    sampling: SamplingConfig = SamplingConfig()
    actor: ActorConfig = ActorConfig()
    learner: LearnerConfig = LearnerConfig()
    evaluator: EvaluatorConfig = EvaluatorConfig()
    bus: BusConfig = BusConfig()
    record: RecordConfig = RecordConfig()
    supervision: SupervisionConfig = SupervisionConfig()

    @model_validator(mode="before")
    @classmethod
    def _own_env_section_only(cls, values: Any) -> Any:
        """A known env, its section (defaults where absent), and no other env's section."""
        if not isinstance(values, dict):
            return values
        env = values.get("env")
        if env not in ENVS:
            raise ValueError(f"unknown env {env!r}; choose one of: {', '.join(ENVS)}")
        foreign = [name for name in ENVS if name != env and values.get(name) is not None]
        if foreign:
            raise ValueError(f"section {foreign[0]!r} configures the {foreign[0]} env, and this run's env is {env}")
        return {**values, env: values.get(env) or {}}

    @property
    def method(self) -> str:
        """The method's name in results: the action representation (with the embedder's input where
        it is not the paper's), the policy, then the ablations this run makes to its preset
        (`hvae-utility`, `hvae-moves-utility`, `random-nearest`, `hvae-xy-utility-fixed-no-entropy`)."""
        preset = _reference_config(self.env, self.preset)
        parts = [self.embedding.method.replace("_", "-"), *self._embedder_input(), self.policy.kind]
        if self.sampling.mode != preset.sampling.mode:
            parts.append(self.sampling.mode)
        if self.ppo.entropy_coef == 0 and preset.ppo.entropy_coef != 0:
            parts.append("no-entropy")
        if self.policy.kind == "nearest" and self.policy.point_entropy != PolicyConfig().point_entropy:
            parts.append(f"entropy-{self.policy.point_entropy}")
        return "-".join(parts)

    def _embedder_input(self) -> list[str]:
        """The env's choice of what a learned embedder reads, where it is not the paper's."""
        if not self.embedding.learned:
            return []
        section = self.env_section()
        reference = type(section)()
        return [str(getattr(section, name)) for name in EMBEDDER_INPUT_FIELDS
                if name in type(section).model_fields and getattr(section, name) != getattr(reference, name)]

    def env_section(self) -> Section:
        return getattr(self, self.env)

    def to_json(self) -> str:
        return self.model_dump_json(indent=2, exclude={name for name in ENVS if name != self.env})


RunConfig = create_model(
    "RunConfig",
    __base__=RunSettings,
    __doc__="A run's whole configuration: `RunSettings` and a section per env of the registry (only the run's own is set).",
    __module__=__name__,
    **{name: (entry.config | None, None) for name, entry in ENVS.items()},
)


def load_config(env: str, preset: str, overrides: list[str] = (), seed: int | None = None) -> RunConfig:
    """The resolved config of `preset` for `env`, with `key=value` overrides applied in order."""
    if env not in ENVS:
        raise UserError(f"unknown env {env!r}; choose one of: {', '.join(ENVS)}")
    values = _preset_values(env, preset)
    values.update(env=env, preset=preset)
    if seed is not None:
        values["seed"] = seed
    for override in overrides:
        _apply_override(values, override)
    return _validate(values, f"preset {env}/{preset}")


@functools.cache
def _reference_config(env: str, preset: str) -> RunSettings:
    """`preset` of `env` without overrides, against which a run's ablations are named (the
    defaults where there is no such preset)."""
    try:
        return load_config(env, preset)
    except UserError:
        return _validate({"env": env, "preset": preset}, "defaults")


def load_saved_config(path: str | Path) -> RunConfig:
    """A config saved with a run (`config.json`)."""
    try:
        values = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"no config at {path}: is it a run directory?") from None
    except (OSError, ValueError) as error:
        raise UserError(f"cannot read config {path}: {error}") from None
    if isinstance(values, dict) and values.get("env") in ENVS:
        # Configs saved before a run's config held only its own env's section hold every env's.
        values = {name: value for name, value in values.items() if name not in ENVS or name == values["env"]}
    return _validate(values, str(path))


OPERATIONAL_SECTIONS = ("bus", "record", "supervision")
"""Sections that say how a run is carried out (its bus, its recording, its restarts), not what it
computes: a run may resume with other values of them."""


def setting_changes(saved: RunConfig, new: RunConfig) -> list[str]:
    """`key: old -> new` (dotted keys) for every setting that differs between `saved` and `new`,
    but OPERATIONAL_SECTIONS and HOW_RUN_FIELDS: a run may resume on another device or thread
    count (a checkpoint loads onto any device and the minibatch RNG is the CPU's; the updates'
    rounding then differs from an uninterrupted run's)."""
    return _changes(saved, new, lambda key: key.split(".", 1)[0] not in OPERATIONAL_SECTIONS
                    and key.rsplit(".", 1)[-1] not in HOW_RUN_FIELDS)


def _changes(old: RunConfig, new: RunConfig, counts: Callable[[str], bool]) -> list[str]:
    """`key: old -> new` for every dotted key that `counts` and whose value differs."""
    old_values, new_values = _flatten(json.loads(old.to_json())), _flatten(json.loads(new.to_json()))
    return [f"{key}: {_shown(old_values.get(key))} -> {_shown(new_values.get(key))}"
            for key in {**old_values, **new_values} if counts(key) and old_values.get(key) != new_values.get(key)]


HOW_RUN_FIELDS = ("device", "torch_threads")
"""Field names, in any section, that say where and on how many threads a part runs, not what it computes."""


EMBEDDING_PROGRESS_FIELDS = ("checkpoint_every",)
"""Fields of the embedding section that say how its training is saved, not what it learns."""


def embedding_changes(source: RunConfig, new: RunConfig) -> list[str]:
    """`key: source -> new` for every setting that the embeddings of `source` depend on and that
    `new` has otherwise: the seed, the env and its section, and the embedding section (how and
    where it runs left out); empty when `new` may use the embeddings `source` built."""
    depends = {"seed", "env", "embedding", source.env, new.env}
    return _changes(source, new, lambda key: key.split(".", 1)[0] in depends
                    and key.rsplit(".", 1)[-1] not in (*HOW_RUN_FIELDS, *EMBEDDING_PROGRESS_FIELDS))


def preset_changes(run: RunConfig) -> list[str]:
    """`key=value` (dotted keys) for every setting that `run` has other than its preset as the
    preset reads now: what `--set` changed, or what the preset has changed since the run. The
    seed, OPERATIONAL_SECTIONS, HOW_RUN_FIELDS and the settings that `RunConfig.method` names
    are left out."""
    preset = _flatten(json.loads(_reference_config(run.env, run.preset).to_json()))
    named = {"embedding.method", "policy.kind", "sampling.mode", *(f"{run.env}.{name}" for name in EMBEDDER_INPUT_FIELDS)}
    return [f"{key}={json.dumps(value)}" for key, value in _flatten(json.loads(run.to_json())).items()
            if key != "seed" and key not in named and key.split(".", 1)[0] not in OPERATIONAL_SECTIONS
            and key.rsplit(".", 1)[-1] not in HOW_RUN_FIELDS and preset.get(key) != value]


def config_summary(run: RunConfig) -> str:
    """The resolved config in one line: env, preset, seed, then every setting that differs from
    the paper's defaults (what the preset and the overrides changed)."""
    defaults = _flatten(json.loads(RunConfig(env=run.env, preset=run.preset, seed=run.seed).to_json()))
    changed = [f"{key}={_shown(value)}" for key, value in _flatten(json.loads(run.to_json())).items() if defaults.get(key) != value]
    return f"{run.env} / {run.preset} / seed {run.seed}; settings other than the paper's: {', '.join(changed) or 'none'}"


def _flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _shown(value: Any) -> str:
    return "(absent)" if value is None else json.dumps(value)


def preset_names(env: str) -> list[str]:
    folder = resources.files("actgen.presets").joinpath(env)
    if not folder.is_dir():
        return []
    return sorted(item.name.removesuffix(".toml") for item in folder.iterdir() if item.name.endswith(".toml"))


def _preset_values(env: str, preset: str) -> dict[str, Any]:
    path = resources.files("actgen.presets").joinpath(env, f"{preset}.toml")
    if not path.is_file():
        raise UserError(f"unknown preset {preset!r} for {env}; choose one of: {', '.join(preset_names(env)) or '(none yet)'}")
    return tomllib.loads(path.read_text())


def _apply_override(values: dict[str, Any], override: str) -> None:
    key, separator, text = override.partition("=")
    if not separator or not key.strip():
        raise UserError(f"bad override {override!r}: expected key=value, such as ppo.lr=3e-4")
    *parents, leaf = key.strip().split(".")
    node = values
    for part in parents:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise UserError(f"bad override {override!r}: {part!r} is not a section")
    node[leaf] = _parse_value(text.strip())


def _parse_value(text: str) -> Any:
    """A TOML value (`3`, `1e-3`, `true`, `[1, 2]`, `"a"`); anything else is taken as a string."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def _validate(values: dict[str, Any], origin: str) -> RunConfig:
    try:
        return RunConfig.model_validate(values)
    except ValidationError as error:
        raise UserError(f"bad config ({origin}): {_describe(error.errors()[0])}") from None


def _describe(error: dict[str, Any]) -> str:
    """One pydantic error as `where: what` (what was given, or the key it looks like a typo of)."""
    where = ".".join(str(part) for part in error["loc"])
    if error["type"] == "extra_forbidden":
        return f"unknown key {where}{_did_you_mean(error['loc'])}"
    message = error["msg"].removeprefix("Value error, ")
    given = f" (got {error['input']!r})" if error["type"] not in ("value_error", "missing") else ""
    return f"{where + ': ' if where else ''}{message}{given}"


def _did_you_mean(location: tuple[str | int, ...]) -> str:
    """`; did you mean x.y?` for the known key closest to the unknown one at `location`, or ''."""
    *parents, unknown = location
    section: type[BaseModel] = RunConfig
    for part in parents:
        section = _section_type(section.model_fields[str(part)].annotation)
    close = difflib.get_close_matches(str(unknown), list(section.model_fields), n=1)
    return f"; did you mean {'.'.join([*map(str, parents), close[0]])}?" if close else ""


def _section_type(annotation: Any) -> type[BaseModel]:
    """The section class of a field annotated `SomeSection` or `SomeSection | None`."""
    for candidate in (annotation, *get_args(annotation)):
        if isinstance(candidate, type) and issubclass(candidate, BaseModel):
            return candidate
    raise TypeError(f"{annotation!r} is not a config section")
