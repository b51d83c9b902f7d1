"""The stacking embedders: the picture codec on real shape pictures, and embedding_quality for
the ground-truth features and random embeddings."""

from __future__ import annotations

import json
from functools import partial

import numpy as np
import pytest
import torch

from actgen.config import load_config
from actgen.datasets import Manifest, generate
from actgen.embedding.codecs import PictureCodec
from actgen.embedding.hvae import HierarchicalVAE
from actgen.embedding.pipeline import build_embeddings
from actgen.embedding.vae import TrajectoryVAE
from actgen.envs.stacking.datasets import shape_views
from actgen.envs.suite import get_suite
from actgen.runs import RunDir

SUITE = get_suite("stacking")
SIZE = 16


def test_the_picture_codec_reads_real_shape_pictures_and_starts_from_their_mean(tmp_path):
    manifest = Manifest(env="stacking", kind="image", num_actions=3, samples_per_action=2, sample_shape=(3, SIZE, SIZE), dtype="uint8", seed=0,
                        chunk_actions=3)
    dataset = generate(tmp_path, manifest, partial(shape_views, image_size=SIZE, views=2, seed=0), progress=False)
    codec = SUITE.sample_codec(load_config("stacking", "smoke"), dataset, np.array([0, 1]))
    assert isinstance(codec, PictureCodec) and not codec.autoregressive and codec.features == 16 * 2 * 2
    mean = dataset.gather(np.array([0, 1])).reshape(-1, 3, SIZE, SIZE).mean(axis=0) / 255 - 0.5
    np.testing.assert_allclose(torch.sigmoid(codec.logit_offset).detach().numpy() - 0.5, np.clip(mean, -0.499, 0.499), atol=1e-4)
    model = HierarchicalVAE(codec, action_dim=4, instance_dim=4, encoder_dim=8, hidden_dim=8, statistic_dim=8)
    assert torch.isfinite(model.elbo_terms(torch.from_numpy(dataset.gather(np.arange(3)))).loss())
    assert model.eval().embed(torch.from_numpy(np.array(dataset.samples(2)))).shape == (4,)
    flat = TrajectoryVAE(SUITE.sample_codec(load_config("stacking", "smoke"), dataset, np.array([0, 1])), latent_dim=4, encoder_dim=8, hidden_dim=8)
    assert torch.isfinite(flat.elbo_terms(torch.from_numpy(dataset.gather(np.arange(3)).reshape(6, 3, SIZE, SIZE))).loss())


@pytest.mark.parametrize("method", ["ground_truth", "random"])
def test_embedding_quality_of_stacking_probes_type_scale_and_angle_and_counts_same_type_neighbours(method, tmp_path):
    run = load_config("stacking", "smoke", [f"embedding.method={method}"])
    build_embeddings(run, SUITE, tmp_path, progress=False)
    quality = json.loads(RunDir(tmp_path).embedding_quality.read_text())
    probes = [quality[f"probe_r2_{name}_test"] for name in ("type", "scale", "angle")]
    if method == "ground_truth":  # type, scale and angle are columns of the ground-truth features
        assert probes == pytest.approx([1.0, 1.0, 1.0])
    else:
        assert max(probes) < 0.2 and quality["nn_same_type_test"] < 0.5
