"""The action embedder: the HVAE learns, q(c | D) ignores the order of D, equal-size clusters, and
the embeddings file holds what the spec says."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from k_means_constrained import KMeansConstrained

from actgen.config import EmbeddingConfig
from actgen.embedding.clusters import equal_size_clusters
from actgen.embedding.codecs import GaussianDisplacements, GaussianFeatures, GaussianMoves
from actgen.embedding.hvae import ElboTerms, FlatTrajectoryDecoder, HierarchicalVAE, TrajectoryDecoder
from actgen.embedding.networks import FlatTrajectoryEncoder, GaussianLayer
from actgen.embedding.table import EmbeddingTable
from actgen.embedding.train import EmbedderTrainer, kl_weight
from actgen.envs.gridworld.suite import ground_truth_features
from actgen.splits import reference_splits

ACTIONS, SAMPLES, STEPS = 8, 16, 6
GRID = 20


def straight_line_datasets(seed: int = 0) -> torch.Tensor:
    """[A, S, T, 2] (x, y) trajectories: action a moves by its own constant step from random starts."""
    rng = np.random.default_rng(seed)
    moves = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [-1, -1], [1, -1], [-1, 1]])
    starts = rng.integers(5, GRID - 5, size=(ACTIONS, SAMPLES, 1, 2))
    steps = np.arange(STEPS).reshape(1, 1, STEPS, 1)
    return torch.from_numpy(starts + moves[:, None, None, :] * steps).float()


def gaussian_codec() -> GaussianFeatures:
    centre = np.full(2, (GRID - 1) / 2, dtype=np.float32)
    return GaussianFeatures(centre, centre)


def small_hvae(seed: int = 0, encoder: str = "lstm", decoder: str = "lstm") -> HierarchicalVAE:
    torch.manual_seed(seed)
    return HierarchicalVAE(gaussian_codec(), action_dim=4, instance_dim=4, encoder_dim=16, hidden_dim=16, statistic_dim=16,
                           encoder=encoder, steps=STEPS, decoder=decoder)


@pytest.mark.parametrize("optimizer, encoder, decoder", [("radam", "lstm", "lstm"), ("adam", "lstm", "lstm"), ("adam", "mlp", "lstm"), ("adam", "mlp", "mlp")])
def test_hvae_loss_falls_on_a_tiny_dataset(tmp_path, optimizer, encoder, decoder):
    data = straight_line_datasets()
    model = small_hvae(encoder=encoder, decoder=decoder)
    config = EmbeddingConfig(epochs=150, lr=5e-3, batch_actions=ACTIONS, samples_per_action=SAMPLES, action_dim=4, ema_decay=0.0,
                             optimizer=optimizer, kl_warmup_batches=50)

    def loss() -> float:
        torch.manual_seed(1)  # the same reparameterisation noise before and after
        with torch.no_grad():
            return float(model.elbo_terms(data).loss())

    before = loss()
    EmbedderTrainer(model, data, config, hierarchical=True, seed=0, checkpoint=tmp_path / "checkpoint.pt", fingerprint="test").run(progress=False)
    after = loss()
    assert after < 0.5 * before, (before, after)  # 101 -> 46 here


def test_the_trainers_adam_and_clamp_give_the_per_tensor_loops_weights_bit_for_bit(tmp_path):
    """The trainer clamps and steps Adam over all parameters at once (foreach); 40 steps of that and of
    torch's per-tensor loops, on two copies of one HVAE with the same batches and noise, end on equal weights."""
    data = straight_line_datasets()
    config = EmbeddingConfig(lr=5e-3, batch_actions=ACTIONS, samples_per_action=SAMPLES, action_dim=4, optimizer="adam", grad_clamp=0.01)
    per_tensor, together = small_hvae(), small_hvae()
    trainer = EmbedderTrainer(together, data, config, hierarchical=True, seed=0, checkpoint=tmp_path / "c.pt", fingerprint="test")
    assert trainer.optimizer.defaults["foreach"] is True
    loop = torch.optim.Adam(per_tensor.parameters(), lr=config.lr, foreach=False)
    for step in range(40):
        for model, optimizer, foreach in ((per_tensor, loop, False), (together, trainer.optimizer, True)):
            torch.manual_seed(step)
            optimizer.zero_grad(set_to_none=True)
            model.elbo_terms(data).loss().backward()
            torch.nn.utils.clip_grad_value_(model.parameters(), config.grad_clamp, foreach=foreach)
            optimizer.step()
    assert all(torch.equal(a, b) for a, b in zip(per_tensor.parameters(), together.parameters(), strict=True))
    assert not any(torch.equal(a, b) for a, b in zip(together.parameters(), small_hvae().parameters(), strict=True))  # they trained


def test_a_hierarchical_batch_holds_distinct_samples_of_each_chosen_action_only(tmp_path):
    """Each sample is labelled (action, sample index): a batch item is `samples_per_action`
    different samples of one action, and over many batches every sample of it is drawn."""
    actions, samples, count = 4, 12, 5
    labels = torch.stack(torch.meshgrid(torch.arange(actions), torch.arange(samples), indexing="ij"), dim=-1).float()[:, :, None, :]
    config = EmbeddingConfig(batch_actions=2, samples_per_action=count)
    trainer = EmbedderTrainer(torch.nn.Linear(1, 1), labels, config, hierarchical=True, seed=0, checkpoint=tmp_path / "c.pt", fingerprint="test")
    drawn = {action: set() for action in range(actions)}
    for _ in range(50):
        chosen = torch.tensor([1, 3])
        batch = trainer._batch(chosen)
        assert batch.shape == (2, count, 1, 2)
        for item, action in zip(batch, chosen.tolist()):
            assert item[:, 0, 0].eq(action).all()
            indices = item[:, 0, 1].long().tolist()
            assert len(set(indices)) == count
            drawn[action].update(indices)
    assert drawn[1] == drawn[3] == set(range(samples)) and drawn[0] == drawn[2] == set()


def test_the_flat_encoder_reads_the_steps_in_order_and_only_its_own_length():
    encoder = FlatTrajectoryEncoder(features=2, steps=3, hidden=8)
    steps = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]])
    first = encoder.net[0]
    with torch.no_grad():
        first.weight.zero_()
        first.weight[0, 2], first.weight[0, 4] = -1.0, 1.0  # feature 0 = x2 - x1, the second move's x
    with torch.no_grad():
        assert float(first(steps.flatten(-2))[0, 0]) == 0.0
        assert float(first(steps.flip(-2).flatten(-2))[0, 0]) == -1.0  # the same steps reversed: another move
    assert encoder(steps).shape == (1, 8)
    with pytest.raises(ValueError, match="reads 3 steps, got 4"):
        encoder(torch.zeros(1, 4, 2))


def test_the_kl_weight_rises_linearly_over_the_warmup_and_the_loss_scales_only_the_kl():
    assert [kl_weight(batch, warmup_batches=4) for batch in (0, 1, 2, 4, 9)] == [0.0, 0.25, 0.5, 1.0, 1.0]
    assert kl_weight(0, warmup_batches=0) == 1.0
    terms = ElboTerms(reconstruction=torch.tensor(-10.0), kl_action=torch.tensor(1.0), kl_instance=torch.tensor(3.0))
    assert float(terms.loss()) == 4.0 + 10.0
    assert float(terms.loss(reconstruction_weight=2.0, kl_weight=0.5)) == 0.5 * 4.0 / 2.0 + 2.0 * 10.0


def test_displacement_inputs_are_the_trajectory_less_its_start_over_the_scale():
    codec = GaussianDisplacements(scale=np.array([5.0, 5.0], dtype=np.float32))
    trajectory = torch.tensor([[40.0, 12.0], [41.0, 12.0], [41.0, 13.0], [40.0, 13.0]])
    expected = torch.tensor([[0.0, 0.0], [0.2, 0.0], [0.2, 0.2], [0.0, 0.2]])
    torch.testing.assert_close(codec.inputs(trajectory), expected)
    torch.testing.assert_close(codec.inputs(trajectory + 25.0), expected)


def test_displacement_likelihood_scores_the_predicted_displacements_by_hand():
    codec = GaussianDisplacements(scale=np.array([5.0, 5.0], dtype=np.float32))  # log-variances start at 0
    trajectory = torch.tensor([[40.0, 12.0], [41.0, 12.0], [41.0, 14.0]])
    prediction = torch.tensor([[0.2, 0.0], [0.2, 0.2]])  # (1, 0) then (1, 1) cells from the start
    errors = torch.tensor([0.0, 0.0, 0.0, 1.0])  # the second step is one cell further in y
    by_hand = float((-0.5 * (errors**2 + math.log(2 * math.pi))).sum())
    with torch.no_grad():
        assert float(codec.log_likelihood(prediction, trajectory)) == pytest.approx(by_hand)
        assert float(codec.log_likelihood(prediction, trajectory - 7.0)) == pytest.approx(by_hand)


def test_move_inputs_are_each_steps_change_from_the_step_before():
    codec = GaussianMoves(scale=np.ones(2, dtype=np.float32))
    trajectory = torch.tensor([[40.0, 12.0], [41.0, 12.0], [41.0, 13.0], [41.0, 13.0], [40.0, 13.0]])  # E, S, into a wall, W
    expected = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [-1.0, 0.0]])
    torch.testing.assert_close(codec.inputs(trajectory), expected)
    torch.testing.assert_close(codec.inputs(trajectory + 25.0), expected)


def test_move_likelihood_scores_the_predicted_changes_by_hand():
    codec = GaussianMoves(scale=np.ones(2, dtype=np.float32))  # log-variances start at 0
    trajectory = torch.tensor([[40.0, 12.0], [41.0, 12.0], [41.0, 14.0]])  # (1, 0), then (0, 2)
    prediction = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    errors = torch.tensor([0.0, 0.0, 0.0, 1.0])  # the second change is one cell larger in y
    by_hand = float((-0.5 * (errors**2 + math.log(2 * math.pi))).sum())
    with torch.no_grad():
        assert float(codec.log_likelihood(prediction, trajectory)) == pytest.approx(by_hand)
        assert float(codec.log_likelihood(prediction, trajectory - 7.0)) == pytest.approx(by_hand)


def test_action_embedding_ignores_the_order_of_the_dataset():
    data = straight_line_datasets()
    model = small_hvae()
    shuffled = data[0][torch.randperm(SAMPLES, generator=torch.Generator().manual_seed(3))]
    torch.testing.assert_close(model.embed(data[0]), model.embed(shuffled), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(model.embed(data[0]), model.embed(data[0], batch_samples=3), rtol=1e-5, atol=1e-6)
    assert not torch.allclose(model.embed(data[0]), model.embed(data[1]))


def test_clusters_have_sizes_equal_within_one_and_find_separated_groups():
    rng = np.random.default_rng(0)
    centres = 10.0 * np.eye(4)
    vectors = np.concatenate([centre + 0.1 * rng.normal(size=(25, 4)) for centre in centres])
    labels = equal_size_clusters(vectors, 4, seed=0)
    assert sorted(np.bincount(labels)) == [25, 25, 25, 25]
    assert all(len(set(labels[group * 25 : (group + 1) * 25])) == 1 for group in range(4))

    uneven = rng.normal(size=(103, 8))
    odd = equal_size_clusters(uneven, 10, seed=0)
    assert set(np.bincount(odd)) == {10, 11} and odd.dtype == np.int64
    np.testing.assert_array_equal(odd, equal_size_clusters(uneven, 10, seed=0))  # seeded
    with pytest.raises(ValueError):
        equal_size_clusters(vectors, 0, seed=0)


def within_cluster_squares(vectors: np.ndarray, labels: np.ndarray) -> float:
    return float(sum(((vectors[labels == c] - vectors[labels == c].mean(axis=0)) ** 2).sum() for c in np.unique(labels)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clusters_are_as_tight_as_the_constrained_librarys_own_ten_starts(seed):
    vectors = np.random.default_rng(seed).normal(size=(300, 16))
    library = KMeansConstrained(n_clusters=10, size_min=30, size_max=30, random_state=seed).fit(vectors)
    ours = within_cluster_squares(vectors, equal_size_clusters(vectors, 10, seed))
    assert ours == pytest.approx(library.inertia_, rel=0.02)


def test_identical_vectors_still_make_equal_clusters():
    assert np.bincount(equal_size_clusters(np.ones((50, 4)), 5, seed=0)).tolist() == [10] * 5


def test_embeddings_file_holds_ids_vectors_split_and_clusters_of_training_actions(tmp_path):
    splits = reference_splits("grid_rnd")
    vectors = ground_truth_features()
    clusters = equal_size_clusters(vectors[splits.train], 10, seed=0)
    EmbeddingTable.build(vectors, splits, clusters, "ground_truth").save(tmp_path / "embeddings.npz")

    with np.load(tmp_path / "embeddings.npz") as saved:
        assert {"ids", "vectors", "split", "cluster"} <= set(saved.files)
        ids, vectors_saved, split, cluster = saved["ids"], saved["vectors"], saved["split"], saved["cluster"]
    assert ids.dtype == np.int64 and np.array_equal(ids, np.arange(1024))
    assert vectors_saved.dtype == np.float32 and vectors_saved.shape == (1024, vectors.shape[1])
    assert [int((split == code).sum()) for code in (0, 1, 2)] == [512, 256, 256]
    assert cluster.dtype == np.int64
    assert (cluster[split != 0] == -1).all() and set(cluster[split == 0]) == set(range(10))
    np.testing.assert_array_equal(np.flatnonzero(split == 0), np.sort(splits.train))
    loaded = EmbeddingTable.load(tmp_path / "embeddings.npz")
    assert loaded.method == "ground_truth" and loaded.model_id == EmbeddingTable.build(vectors, splits, clusters, "x").model_id


@torch.no_grad()
def test_the_latents_batch_norm_standardises_the_whole_output_but_not_each_dimension():
    torch.manual_seed(0)
    layer = GaussianLayer(in_features=3, dim=4, batch_norm=True)
    for scale in (1.0, 1e3):
        inputs = scale * torch.randn(64, 3)
        mean, logvar = layer(inputs)
        raw = layer.mean(inputs)
        by_hand = (raw - raw.mean()) / torch.sqrt(raw.var(unbiased=False) + 1e-3)
        torch.testing.assert_close(mean, by_hand, rtol=1e-4, atol=1e-5)
        assert torch.equal(logvar, layer.logvar.expand(64, 4))
    # One channel for the whole tensor: with inputs that barely differ, the spread is between the
    # dimensions' offsets, and each dimension still barely differs between inputs.
    mean, _ = layer(1e-3 * torch.randn(64, 3))
    assert float(mean.std(unbiased=False)) > 0.95 and float(mean.std(dim=0).max()) < 0.05


@torch.no_grad()
def test_a_decoder_that_predicts_changes_repeats_the_first_step_when_it_outputs_nothing():
    codec = gaussian_codec()
    inputs = codec.inputs(straight_line_datasets()[0])  # [S, T, 2]
    for predicts_change, expected in ((True, inputs[:, :1]), (False, torch.zeros_like(inputs[:, :1]))):
        decoder = TrajectoryDecoder(codec, condition_dim=3, hidden=8, predicts_change=predicts_change)
        torch.nn.init.zeros_(decoder.out.weight)
        torch.nn.init.zeros_(decoder.out.bias)
        predictions = decoder(torch.randn(len(inputs), 3), inputs)
        torch.testing.assert_close(predictions, expected.expand(-1, STEPS - 1, -1))


@torch.no_grad()
def test_the_flat_decoder_adds_its_changes_up_from_the_first_step():
    codec = gaussian_codec()
    inputs = codec.inputs(straight_line_datasets()[0])  # [S, T, 2]
    changes = torch.tensor([[1.0, -2.0], [0.5, 0.0], [0.0, 3.0], [-1.0, -1.0], [2.0, 0.25]])  # [T-1, 2]
    for predicts_change, expected in ((True, inputs[:, :1] + changes.cumsum(dim=0)), (False, changes.expand(len(inputs), -1, -1))):
        decoder = FlatTrajectoryDecoder(codec, condition_dim=3, hidden=8, steps=STEPS, predicts_change=predicts_change)
        output = decoder.body[-1]
        torch.nn.init.zeros_(output.weight)
        output.bias.copy_(changes.flatten())
        torch.testing.assert_close(decoder(torch.randn(len(inputs), 3), inputs), expected.expand(len(inputs), -1, -1))


@torch.no_grad()
def test_the_flat_decoder_reads_the_condition_and_the_first_step_only():
    torch.manual_seed(0)
    codec = gaussian_codec()
    inputs = codec.inputs(straight_line_datasets()[0])
    decoder = FlatTrajectoryDecoder(codec, condition_dim=3, hidden=8, steps=STEPS)
    condition = torch.randn(len(inputs), 3)
    predictions = decoder(condition, inputs)
    assert predictions.shape == (len(inputs), STEPS - 1, 2)
    later_changed = torch.cat([inputs[:, :1], inputs[:, 1:] + 5.0], dim=1)
    torch.testing.assert_close(decoder(condition, later_changed), predictions)
    first_changed = torch.cat([inputs[:, :1] + 5.0, inputs[:, 1:]], dim=1)
    assert not torch.allclose(decoder(condition, first_changed), predictions)
    assert not torch.allclose(decoder(condition + 1.0, inputs), predictions)
    with pytest.raises(ValueError, match="predicts 6 steps, got 5"):
        decoder(condition, inputs[:, :-1])
