"""Forward + backward time and size of the camera encoder (ResNet-18 GN + spatial softmax), one camera.

    python benchmarks/vision_encoder.py [--width 64] [--batch 8] [--repeats 3] [--json]

A full-width (width 64) `CameraEncoder` for one camera in training mode (random 0.9 crop of a
240 x 320 uint8 image, so the network sees 216 x 288), 32 keypoints, 64 features; one step is the
forward pass, a scalar loss and the backward pass (gradients zeroed in between). Median wall-clock
time over the repeats after one warm-up, on CPU, torch threads as printed; parameter count per camera.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from manidp.policies.diffusion.vision import CameraEncoder


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--image-width", type=int, default=320)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.manual_seed(0)
    size = (args.height, args.image_width)
    encoder = CameraEncoder(("cam",), image_size=size, width=args.width).train()
    n_params = sum(p.numel() for p in encoder.parameters())
    n_backbone = sum(p.numel() for p in encoder.nets["cam"].backbone.parameters())
    gen = torch.Generator().manual_seed(0)
    images = {"cam": torch.randint(0, 256, (args.batch, *size, 3), dtype=torch.uint8, generator=gen)}

    def step() -> None:
        encoder.zero_grad(set_to_none=True)
        encoder(images, gen).square().mean().backward()

    step()
    samples = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        step()
        samples.append(time.perf_counter() - start)
    report = {
        "forward_backward_ms": 1e3 * statistics.median(samples),
        "per_image_ms": 1e3 * statistics.median(samples) / args.batch,
        "params_per_camera": n_params,
        "backbone_params": n_backbone,
        "width": args.width,
        "batch": args.batch,
        "image_size": list(size),
        "crop_size": list(encoder.crop_size),
        "output_dim": encoder.output_dim,
        "torch_threads": torch.get_num_threads(),
    }
    if args.json:
        print(json.dumps(report))
        return
    print(
        f"CameraEncoder, 1 camera, width {args.width}, batch {args.batch}, {size[0]}x{size[1]} uint8 "
        f"(crop {encoder.crop_size[0]}x{encoder.crop_size[1]}), CPU, torch threads {report['torch_threads']}"
    )
    print(
        f"forward+backward {report['forward_backward_ms']:.0f} ms (median of {args.repeats}), "
        f"{report['per_image_ms']:.0f} ms per image"
    )
    print(
        f"parameters per camera {n_params / 1e6:.2f} M (backbone {n_backbone / 1e6:.2f} M), "
        f"output_dim {encoder.output_dim}"
    )


if __name__ == "__main__":
    main()
