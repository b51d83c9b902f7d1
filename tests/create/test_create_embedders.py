"""The CREATE embedders: the video codec on real probe videos, and embedding_quality for the
ground-truth features and random embeddings."""

from __future__ import annotations

import json
from functools import partial

import numpy as np
import pytest
import torch

from actgen.config import load_config
from actgen.datasets import Manifest, generate
from actgen.embedding.codecs import MaskedVideoCodec
from actgen.embedding.hvae import HierarchicalVAE
from actgen.embedding.pipeline import build_embeddings
from actgen.envs.create.datasets import WINDOW, video_samples
from actgen.envs.suite import get_suite
from actgen.runs import RunDir

SUITE = get_suite("create")
RESOLUTION = 16


def test_the_video_codec_reads_real_probe_videos_and_starts_from_their_mean_frame(tmp_path):
    manifest = Manifest(env="create", kind="video", num_actions=3, samples_per_action=2, sample_shape=(WINDOW, 1, RESOLUTION, RESOLUTION),
                        dtype="uint8", seed=0, chunk_actions=3)
    dataset = generate(tmp_path, manifest, partial(video_samples, samples=2, seed=0, resolution=RESOLUTION), progress=False)
    run = load_config("create", "smoke", ["create.embedding_input=video"])
    codec = SUITE.sample_codec(run, dataset, np.array([0, 1]))
    assert isinstance(codec, MaskedVideoCodec) and codec.features == 16 * 2 * 2
    training = dataset.gather(np.array([0, 1])).reshape(-1, 1, RESOLUTION, RESOLUTION)
    np.testing.assert_allclose(torch.sigmoid(codec.logit_offset[:1]).detach().numpy() - 0.5,
                               np.clip(training.mean(axis=0) / 255 - 0.5, -0.499, 0.499), atol=1e-4)
    model = HierarchicalVAE(codec, action_dim=4, instance_dim=4, encoder_dim=8, hidden_dim=8, statistic_dim=8)
    terms = model.elbo_terms(torch.from_numpy(dataset.gather(np.arange(3))))
    assert torch.isfinite(terms.loss())


@pytest.mark.parametrize("method", ["ground_truth", "random"])
def test_embedding_quality_of_create_probes_the_parameters_and_counts_same_type_neighbours(method, tmp_path):
    run = load_config("create", "smoke", [f"embedding.method={method}"])
    build_embeddings(run, SUITE, tmp_path, progress=False)
    quality = json.loads(RunDir(tmp_path).embedding_quality.read_text())
    assert {"probe_r2_parameters_test", "probe_r2_angle_test", "nn_same_type_test"} <= quality.keys()
    if method == "ground_truth":  # the parameters are columns of the ground-truth features
        assert quality["probe_r2_parameters_test"] == pytest.approx(1.0) and quality["probe_r2_angle_test"] == pytest.approx(1.0)
        assert quality["nn_same_type_test"] > 0.9
    else:
        assert quality["probe_r2_parameters_test"] < 0.2 and quality["nn_same_type_test"] < 0.5
