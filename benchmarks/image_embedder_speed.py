"""How fast the image codecs train on one core: CPU milliseconds per frame for a forward and
backward pass of the frame encoder and decoder with the likelihood, as the HVAE runs them.

    python benchmarks/image_embedder_speed.py [--frames 1022] [--repeats 3]

Prints, for CREATE's 48 x 48 grayscale videos (7 frames a sample, the decoder drawing 6) and
stacking's RGB pictures at 48 and 84 pixels, the best of `--repeats` CPU times (process time, so
that other work on a shared machine counts less) divided by the frames encoded.
"""

from __future__ import annotations

import argparse
import time

import torch

from actgen.embedding.codecs import MaskedVideoCodec, PictureCodec, PixelCodec

VIDEO_STEPS = 7


def cpu_ms_per_frame(codec: PixelCodec, raw: torch.Tensor, repeats: int) -> float:
    frames = raw.shape[:-3].numel()
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        features = codec.inputs(raw)
        prediction = features[..., 1:, :] if codec.autoregressive else features
        codec.log_likelihood(prediction, raw).sum().backward()
        best = min(best, time.process_time() - start)
    return best / frames * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1022)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    samples = args.frames // VIDEO_STEPS
    video = torch.randint(0, 256, (samples, VIDEO_STEPS, 1, 48, 48), dtype=torch.uint8)
    print(f"CREATE video 48 x 48: {cpu_ms_per_frame(MaskedVideoCodec(1, 48), video, args.repeats):.3f} CPU ms per frame")
    for size in (48, 84):
        pictures = torch.randint(0, 256, (args.frames, 3, size, size), dtype=torch.uint8)
        print(f"stacking pictures {size} x {size}: {cpu_ms_per_frame(PictureCodec(3, size), pictures, args.repeats):.3f} CPU ms per picture")


if __name__ == "__main__":
    main()
