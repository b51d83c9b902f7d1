"""The embedders of pictures and videos: the frame CNNs' shapes, the masked video codec and the
picture codec scored by hand, and the HVAE learning from pictures and videos."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from actgen.config import EmbeddingConfig
from actgen.embedding.codecs import MaskedVideoCodec, PictureCodec, composite_over, frame_statistics, pixels
from actgen.embedding.hvae import HierarchicalVAE, SampleDecoder, TrajectoryDecoder
from actgen.embedding.networks import FrameDecoder, FrameEncoder, halvings
from actgen.embedding.quality import parameter_and_type_quality
from actgen.embedding.train import EmbedderTrainer
from actgen.embedding.vae import TrajectoryVAE

LOG_2PI = math.log(2 * math.pi)


@pytest.mark.parametrize(("size", "widths", "features"), [
    (48, [48, 24, 12, 6, 3], 32 * 3 * 3),  # the reference's 288 features at 48 and 84
    (84, [84, 42, 21, 11, 6, 3], 32 * 3 * 3),
    (16, [16, 8, 4, 2], 16 * 2 * 2),
])
def test_the_frame_cnns_halve_to_a_small_map_and_draw_frames_of_the_input_size(size, widths, features):
    assert halvings(size) == widths
    encoder, decoder = FrameEncoder(3, size), FrameDecoder(4, size)
    frames = torch.rand(5, 3, size, size)
    encoded = encoder(frames)
    assert encoder.features == features and encoded.shape == (5, features)
    assert decoder(encoded).shape == (5, 4, size, size)


def test_the_first_frame_shows_through_where_the_mask_is_zero():
    image = torch.tensor([[0.4, -0.2], [0.1, 0.3]])
    mask = torch.tensor([[1.0, 0.0], [0.5, 0.25]])
    background = torch.tensor([[-0.5, 0.5], [0.3, -0.1]])
    expected = torch.tensor([[0.4, 0.5], [0.5 * 0.1 + 0.5 * 0.3, 0.25 * 0.3 + 0.75 * -0.1]])
    torch.testing.assert_close(composite_over(image, mask, background), expected)


def constant_decoder(codec, biases: list[float]) -> None:
    """Make the codec's decoder draw every pixel of channel k as sigmoid(biases[k]), whatever its input."""
    last = codec.decoder.layers[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(biases))
    codec.eval()


def test_the_video_codec_scores_each_step_as_a_mask_over_the_first_real_frame_by_hand():
    codec = MaskedVideoCodec(channels=1, size=4)
    constant_decoder(codec, [math.log(3), -math.log(3)])  # image 0.75 - 0.5 = 0.25, mask 0.25
    first = np.zeros((4, 4), dtype=np.uint8)
    first[:, 2:] = 255  # left half -0.5, right half 0.5
    video = np.stack([first, np.full((4, 4), 255), np.zeros((4, 4))]).astype(np.uint8)[:, None]
    raw = torch.from_numpy(np.stack([video, video]))  # [2 samples, 3 steps, 1, 4, 4]
    inputs = codec.inputs(raw)
    assert inputs.shape == (2, 3, codec.features)
    prediction = torch.zeros(2, 2, codec.features)

    # every step: 0.25 * 0.25 + 0.75 * (first frame), over the first frame even at step 2
    left, right = 0.0625 + 0.75 * -0.5, 0.0625 + 0.75 * 0.5
    frames = codec.predicted_frames(prediction, raw)
    assert frames.shape == (2, 2, 1, 4, 4)
    torch.testing.assert_close(frames[0, 1, 0, 0], torch.tensor([left, left, right, right]))

    errors = [0.5 - left, 0.5 - right, -0.5 - left, -0.5 - right]  # step 1 all 0.5, step 2 all -0.5; 8 pixels each
    expected = -0.5 * (8 * sum(e**2 for e in errors) + 32 * LOG_2PI)  # log-variance 0
    torch.testing.assert_close(codec.log_likelihood(prediction, raw), torch.tensor([expected, expected]))


def test_the_picture_codec_scores_the_whole_picture_under_clamped_per_pixel_variances_by_hand():
    codec = PictureCodec(channels=3, size=8)
    constant_decoder(codec, [0.0, math.log(3), -math.log(3)])  # pictures drawn 0, 0.25, -0.25
    with torch.no_grad():
        codec.logvar[0] = -10.0  # clamped to -4
        codec.logvar[1] = 1.0
        codec.logvar[2] = 5.0  # clamped to 3
    raw = torch.full((2, 3, 3, 8, 8), 128, dtype=torch.uint8)  # [2 actions, 3 samples, picture]
    assert codec.inputs(raw).shape == (2, 3, 1, codec.features) and not codec.autoregressive
    x = 128 / 255 - 0.5
    expected = sum(
        -0.5 * 64 * ((x - mean) ** 2 * math.exp(-logvar) + logvar + LOG_2PI)
        for mean, logvar in ((0.0, -4.0), (0.25, 1.0), (-0.25, 3.0))
    )
    prediction = torch.zeros(2, 3, 1, codec.features)
    torch.testing.assert_close(codec.log_likelihood(prediction, raw), torch.full((2, 3), expected))


def test_with_the_training_statistics_a_blank_decoder_draws_the_mean_frame_under_its_variance():
    frames = np.zeros((2, 3, 1, 4, 4), dtype=np.uint8)  # 2 samples of 3 frames
    frames[0, :, 0, 0, 0] = 255
    frames[:, :, 0, 1, 1] = [[0, 255, 255], [255, 255, 255]]
    statistics = frame_statistics([frames[:1], frames[1:]])
    expected_mean = np.full((1, 4, 4), -0.5, dtype=np.float32)
    expected_mean[0, 0, 0] = 0.0  # half the frames 0.5, half -0.5
    expected_mean[0, 1, 1] = 0.5 - 1 / 6  # five of six frames 0.5
    np.testing.assert_allclose(statistics.mean, expected_mean, atol=1e-6)
    assert statistics.variance[0, 0, 0] == pytest.approx(0.25) and statistics.variance[0, 2, 2] == 0.0
    codec = MaskedVideoCodec(1, 4, statistics)
    constant_decoder(codec, [0.0, 0.0])
    drawn = codec.decode(torch.zeros(1, codec.features))[0]
    torch.testing.assert_close(drawn[0] - 0.5, torch.from_numpy(expected_mean[0]).clamp(-0.499, 0.499), atol=1e-5, rtol=0)
    torch.testing.assert_close(drawn[1], torch.full((4, 4), 0.5))  # the mask starts even
    assert codec.logvar[0, 0, 0].item() == pytest.approx(math.log(0.25)) and codec.logvar[0, 2, 2].item() == -4.0


def test_pixels_are_the_bytes_over_255_less_a_half():
    torch.testing.assert_close(pixels(torch.tensor([0, 51, 255], dtype=torch.uint8)), torch.tensor([-0.5, -0.3, 0.5]))


def square_pictures(actions: int, samples: int, size: int, seed: int = 0) -> torch.Tensor:
    """uint8 [A, S, 3, size, size]: action a draws a bright square in its own quadrant and colour, at a jittered spot."""
    rng = np.random.default_rng(seed)
    half = size // 2
    pictures = np.zeros((actions, samples, 3, size, size), dtype=np.uint8)
    for action in range(actions):
        top, left = half * (action // 2 % 2), half * (action % 2)
        for sample in range(samples):
            row, column = top + rng.integers(0, half - 2), left + rng.integers(0, half - 2)
            pictures[action, sample, action % 3, row : row + 3, column : column + 3] = 255
    return torch.from_numpy(pictures)


def moving_dot_videos(actions: int, samples: int, size: int, steps: int, seed: int = 0) -> torch.Tensor:
    """uint8 [A, S, T, 1, size, size]: a dot from a random start moves one pixel a step in the action's own direction."""
    rng = np.random.default_rng(seed)
    directions = [(0, 1), (1, 0), (0, -1), (-1, 0)]
    videos = np.zeros((actions, samples, steps, 1, size, size), dtype=np.uint8)
    for action in range(actions):
        down, right = directions[action % 4]
        for sample in range(samples):
            row, column = rng.integers(steps, size - steps, size=2)
            for step in range(steps):
                videos[action, sample, step, 0, row + down * step, column + right * step] = 255
    return torch.from_numpy(videos)


def reconstruction(model, data: torch.Tensor) -> float:
    """The mean log-likelihood of the samples' reconstructions (the same noise each time)."""
    torch.manual_seed(1)
    model.eval()
    with torch.no_grad():
        return float(model.elbo_terms(data).reconstruction)


def train(model, data: torch.Tensor, tmp_path, hierarchical: bool = True) -> None:
    config = EmbeddingConfig(epochs=200, lr=1e-2, batch_actions=len(data), samples_per_action=data.shape[1], action_dim=4, ema_decay=0.0)
    EmbedderTrainer(model, data, config, hierarchical=hierarchical, seed=0, checkpoint=tmp_path / "checkpoint.pt", fingerprint="test").run(progress=False)


def test_the_hvae_learns_pictures_beyond_their_mean_and_tells_their_actions_apart(tmp_path):
    torch.manual_seed(0)
    data = square_pictures(actions=4, samples=8, size=8)
    model = HierarchicalVAE(PictureCodec(3, 8, frame_statistics([data.numpy()])), action_dim=4, instance_dim=4, encoder_dim=16, hidden_dim=16,
                            statistic_dim=16)
    assert isinstance(model.decoder, SampleDecoder)
    before = reconstruction(model, data)  # a decoder that draws the mean picture under its variance
    train(model, data, tmp_path)
    after = reconstruction(model, data)
    assert after > before + 4, (before, after)  # 123.4 -> 130.5 here
    vectors = torch.stack([model.embed(data[a]) for a in range(4)])
    assert torch.pdist(vectors).min() > 0.05


def test_the_hvae_and_the_flat_vae_learn_masked_videos_beyond_their_mean(tmp_path):
    torch.manual_seed(0)
    data = moving_dot_videos(actions=4, samples=6, size=8, steps=3)
    statistics = frame_statistics([data.numpy()])
    model = HierarchicalVAE(MaskedVideoCodec(1, 8, statistics), action_dim=4, instance_dim=4, encoder_dim=16, hidden_dim=16, statistic_dim=16)
    assert isinstance(model.decoder, TrajectoryDecoder)
    before = reconstruction(model, data)
    train(model, data, tmp_path / "hvae")
    after = reconstruction(model, data)
    assert after > before + 8, (before, after)  # 97.5 -> 111.2 here
    flat = TrajectoryVAE(MaskedVideoCodec(1, 8, statistics), latent_dim=4, encoder_dim=16, hidden_dim=16)
    samples = data.flatten(0, 1)
    before = reconstruction(flat, samples)
    train(flat, data, tmp_path / "vae", hierarchical=False)
    after = reconstruction(flat, samples)
    assert after > before + 8, (before, after)
    assert flat.embed(data[0]).shape == (4,)


def test_quality_probes_each_named_parameter_and_counts_same_type_neighbours_by_hand():
    scale = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    constant = np.ones(6)
    types = np.array([0, 1, 0, 1, 1, 0])
    vectors = np.column_stack([scale, np.array([0.0, 10.0, 0.0, 10.0, 0.0, 10.0])])
    fit, score = np.array([0, 1, 2, 3]), np.array([4, 5])
    figures = parameter_and_type_quality(vectors, {"scale": scale, "constant": constant}, types, fit, score)
    # scale is the first coordinate: a perfect probe. The constant has nothing to explain: no figure.
    # Action 4 (5, 0) is nearest action 2 (3, 0), type 0 against its 1; action 5 (6, 10) nearest 3 (4, 10), type 1 against 0.
    assert figures == pytest.approx({"probe_r2_scale_test": 1.0, "nn_same_type_test": 0.0})
    figures = parameter_and_type_quality(vectors, {"scale": scale}, np.array([0, 1, 0, 1, 0, 1]), fit, score)
    assert figures["nn_same_type_test"] == 1.0
