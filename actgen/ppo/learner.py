"""The learner's algorithm, without the bus: accept rollouts, drop stale ones, update, checkpoint."""

from __future__ import annotations

import io
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from actgen.config import RunConfig
from actgen.errors import UserError
from actgen.fileio import atomic_write_bytes
from actgen.policy.baselines import Policy
from actgen.ppo.gae import advantages, next_values
from actgen.ppo.normalize import ReturnScaler
from actgen.ppo.rollout import Rollout
from actgen.ppo.update import Batch, linear_lr, make_optimizer, ppo_update
from actgen.runs import RunDir

CHECKPOINT_FORMAT = "actgen-learner-checkpoint-1"
CHECKPOINT_KEYS = frozenset({"format", "version", "env_steps", "policy", "optimizer", "generator", "reward_scaler", "dropped"})


@dataclass
class UpdateReport:
    version: int
    env_steps: int
    batch_env_steps: int
    rollouts: int
    lags: list[int]
    stats: dict[str, float]
    actors: list[str]
    """The actor of each rollout in the batch."""


class PPOLearner:
    """Gathers rollouts into batches and trains the policy on them with PPO.

    A rollout collected with weights more than `max_policy_lag` versions older than the current
    ones is dropped and counted; the rest are corrected by the PPO ratio, which divides by the
    behaviour log-probabilities the actor recorded. An actor sends its last rollout again when the
    learner comes back from an absence (a link or the router down) still at the version it was
    collected for, since it may have been lost on the way; a copy of one already taken is dropped
    and counted (`duplicate`), so no rollout is trained on twice.
    """

    def __init__(self, policy: Policy, embeddings: torch.Tensor, run: RunConfig, device: torch.device):
        self.policy = policy.to(device)
        self.embeddings = embeddings.to(device)
        self.policy.use_action_embeddings(self.embeddings)
        self.run = run
        self.config = run.ppo
        self.device = device
        self.optimizer = make_optimizer(self.policy, self.config)
        self.generator = torch.Generator().manual_seed(run.seed)
        self.reward_scaler = ReturnScaler(self.config.gamma)
        self.version = 0
        self.env_steps = 0
        self.pending: list[Rollout] = []
        self.dropped: Counter[str] = Counter()
        """Rollouts not trained on, by reason: `stale` and `duplicate` (dropped here), `lost` (never arrived)."""
        self.taken: dict[bytes, int] = {}
        """The digest of every rollout taken that is not yet too stale to come again, with its version."""
        self._last_sequence: dict[str, int] = {}

    @property
    def finished(self) -> bool:
        return self.env_steps >= self.config.total_env_steps

    def offer(self, rollout: Rollout) -> bool:
        """Keep a rollout for the next update, unless it is too stale or a copy of one taken: whether it was kept."""
        self._count_lost(rollout)
        if self._too_stale(rollout):
            self.dropped["stale"] += 1
            return False
        digest = rollout.digest()
        if digest in self.taken:
            self.dropped["duplicate"] += 1
            return False
        self.taken[digest] = rollout.version
        self.pending.append(rollout)
        return True

    def _count_lost(self, rollout: Rollout) -> None:
        """Count the rollouts of an actor that never came: the gaps in its sequence numbers (such
        as one published while this learner was stopped, which reached no one). A number lower
        than the last one starts the count again (the actor restarted); so does a start of the learner."""
        last = self._last_sequence.get(rollout.actor)
        if last is not None and rollout.sequence > last + 1:
            self.dropped["lost"] += rollout.sequence - last - 1
        self._last_sequence[rollout.actor] = rollout.sequence

    def _too_stale(self, rollout: Rollout) -> bool:
        return self.version - rollout.version > self.run.learner.max_policy_lag

    def pending_env_steps(self) -> int:
        return sum(rollout.env_steps for rollout in self.pending)

    def update(self, rollouts: int | None = None) -> UpdateReport:
        """One PPO update on the first `rollouts` pending rollouts in arrival order (all of them by
        default); the version advances by one."""
        taken = self.pending[:rollouts]
        self.pending = self.pending[len(taken) :]
        rollouts = sorted(taken, key=lambda r: (r.actor, r.sequence))
        batch = self._batch(rollouts)
        for group in self.optimizer.param_groups:
            group["lr"] = linear_lr(self.config, self.env_steps)
        stats = ppo_update(self.policy, self.embeddings, self.optimizer, batch, self.config, self.run.policy.param_entropy_coef, self.generator)
        stats["lr"] = self.optimizer.param_groups[0]["lr"]
        if self.policy.normalize_observations:
            # After the update, so that the batch was seen with the statistics the actors used.
            self.policy.obs_norm.update(self.policy.features(batch.obs))
        lags = [self.version - rollout.version for rollout in rollouts]
        batch_env_steps = sum(rollout.env_steps for rollout in rollouts)
        self.version += 1
        self.env_steps += batch_env_steps
        self._expire_pending()
        return UpdateReport(self.version, self.env_steps, batch_env_steps, len(rollouts), lags, stats, [rollout.actor for rollout in rollouts])

    def _expire_pending(self) -> None:
        """Drop (and count) the rollouts still waiting that the new version has made too stale, and
        forget the digests of those taken that could only come again too stale."""
        fresh = [rollout for rollout in self.pending if not self._too_stale(rollout)]
        if len(fresh) < len(self.pending):
            self.dropped["stale"] += len(self.pending) - len(fresh)
            self.pending = fresh
        oldest = self.version - self.run.learner.max_policy_lag
        self.taken = {digest: version for digest, version in self.taken.items() if version >= oldest}

    @torch.no_grad()
    def _batch(self, rollouts: list[Rollout]) -> Batch:
        parts = [self._transitions(rollout) for rollout in rollouts]
        return Batch(*(torch.cat([getattr(part, name) for part in parts]) for name in Batch.__dataclass_fields__))

    def _transitions(self, rollout: Rollout) -> Batch:
        steps, envs = rollout.choice.shape
        obs = self._tensor(rollout.obs).flatten(0, 1)
        value = self.policy.value(obs).view(steps, envs).cpu().numpy()
        last_value = self.policy.value(self._tensor(rollout.last_obs)).cpu().numpy()
        truncated_value = self.policy.value(self._tensor(rollout.truncated_obs)).cpu().numpy() if len(rollout.truncated_obs) else np.zeros(0)
        reward = rollout.reward
        if self.config.normalize_rewards:
            reward = self.reward_scaler.scale(rollout.actor, reward, rollout.terminated | rollout.truncated)
        reached = next_values(value, last_value, rollout.truncated, truncated_value)
        ended = rollout.terminated if self.config.bootstrap_truncation else rollout.terminated | rollout.truncated
        advantage = advantages(reward, value, reached, ended, rollout.truncated, self.config.gamma, self.config.gae_lambda)
        return Batch(
            obs=obs,
            action_sets=self._tensor(rollout.action_sets()).flatten(0, 1),
            choice=self._tensor(rollout.choice).flatten(),
            params=self._tensor(rollout.params).flatten(0, 1),
            logp=self._tensor(rollout.logp).flatten(),
            advantages=self._tensor(advantage).flatten(),
            returns=self._tensor(advantage + value).flatten(),
            values=self._tensor(value).flatten(),
        )

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.array(array)).to(self.device)

    def weights(self) -> dict[str, np.ndarray]:
        """The policy's tensors: float32 parameters and float64 normaliser statistics."""
        return {name: tensor.detach().cpu().numpy() for name, tensor in self.policy.state_dict().items()}

    def save_checkpoint(self, path: Path) -> None:
        state = {
            "format": CHECKPOINT_FORMAT,
            "version": self.version,
            "env_steps": self.env_steps,
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "reward_scaler": self.reward_scaler.state_dict(),
            "dropped": dict(self.dropped),
        }
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    def load_checkpoint(self, path: Path) -> None:
        state = load_checkpoint_state(path, self.device)
        try:
            self.policy.load_state_dict(state["policy"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.generator.set_state(state["generator"].cpu())
            self.reward_scaler.load_state_dict(state["reward_scaler"])
        except (KeyError, RuntimeError, TypeError, ValueError) as error:  # what torch raises for state of another model
            detail = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise UserError(f"checkpoint {path} does not fit this run's policy ({detail}); delete it to start over") from None
        self.version = int(state["version"])
        self.env_steps = int(state["env_steps"])
        self.dropped = Counter(state["dropped"])


def load_checkpoint_state(path: Path, device: torch.device) -> dict:
    """A learner checkpoint's contents, or a UserError naming what is wrong with the file."""
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise UserError(f"no checkpoint at {path}") from None
    except Exception as error:  # torch raises many types for a damaged file
        raise UserError(f"corrupt or truncated checkpoint {path} ({type(error).__name__}); delete it to start over") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"{path} is not an actgen learner checkpoint")
    missing = sorted(CHECKPOINT_KEYS - state.keys())
    if missing:
        raise UserError(f"checkpoint {path} lacks {', '.join(missing)}; delete it to start over")
    return state


def run_policy_weights(run_dir: RunDir, which: str) -> tuple[int, dict[str, np.ndarray]]:
    """(version, tensors) of a run's policy: the best validated ("best") or the learner's latest checkpoint ("latest")."""
    if which == "best":
        return run_dir.load_best_weights()
    state = load_checkpoint_state(run_dir.learner_checkpoint, torch.device("cpu"))
    return int(state["version"]), {name: tensor.numpy() for name, tensor in state["policy"].items()}
