"""CPU cost per frame of the camera encoder for recorded frames larger than its input (issue 22).

    python benchmarks/image_encoder.py [--size 240,320] [--frame 480,640] [--batch 8] [--rounds 5]
                                       [--threads 1] [--json]

One full-width `CameraEncoder` (ResNet-18 GN, width 64, 32 keypoints, 64 features) with
image_size = --size, fed uint8 frames of --frame (ALOHA's 480 x 640; resized inside the encoder by
`fit_images`) and of --size itself (native: no resize). Per frame, median over interleaved rounds
(each case once per round, after one warm-up):

- resize: `fit_images` alone (uint8 -> float, antialiased bilinear to --size);
- inference: the encoder in eval mode without gradients (centre crop), as at evaluation / serving;
- training: forward + backward in training mode (random crop), as in a training step.

Wall-clock on CPU with --threads torch threads; on a machine shared with other jobs the absolute
numbers vary from run to run, the difference between the two inputs (the resize) less so.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import torch

from manidp.policies.diffusion.vision import CameraEncoder, fit_images


def _pair(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.split(","))
    return h, w


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--size", type=_pair, default=(240, 320), help="the encoder's image_size H,W")
    parser.add_argument("--frame", type=_pair, default=(480, 640), help="the recorded frame H,W")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    encoder = CameraEncoder(("cam",), image_size=args.size)
    gen = torch.Generator().manual_seed(0)
    frames = {
        name: torch.randint(0, 256, (args.batch, *hw, 3), dtype=torch.uint8, generator=gen)
        for name, hw in (("recorded", args.frame), ("native", args.size))
    }

    def resize(x: torch.Tensor) -> None:
        fit_images(x.permute(0, 3, 1, 2).float() / 255.0, args.size)

    def inference(x: torch.Tensor) -> None:
        encoder.eval()
        with torch.no_grad():
            encoder({"cam": x})

    def training(x: torch.Tensor) -> None:
        encoder.train()
        encoder.zero_grad(set_to_none=True)
        encoder({"cam": x}, gen).square().mean().backward()

    cases: dict[str, Callable[[torch.Tensor], None]] = {
        "resize": resize,
        "inference": inference,
        "training": training,
    }
    times: dict[str, list[float]] = {f"{c}/{f}": [] for c in cases for f in frames}
    for run in range(args.rounds + 1):  # round 0 warms up
        for case, fn in cases.items():
            for name, x in frames.items():
                if case == "resize" and name == "native":
                    continue  # fit_images returns native frames untouched
                start = time.perf_counter()
                fn(x)
                if run:
                    times[f"{case}/{name}"].append(time.perf_counter() - start)
    per_frame = {k: 1e3 * statistics.median(v) / args.batch for k, v in times.items() if v}
    report = {
        "ms_per_frame": per_frame,
        "image_size": list(args.size),
        "frame": list(args.frame),
        "batch": args.batch,
        "rounds": args.rounds,
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }
    if args.json:
        print(json.dumps(report))
        return
    (h, w), (fh, fw) = args.size, args.frame
    print(
        f"CameraEncoder width 64 at {h}x{w}, batch {args.batch}, CPU, {report['torch_threads']} torch "
        f"thread(s), median of {args.rounds} interleaved rounds, ms per frame:"
    )
    print(f"  resize {fh}x{fw} -> {h}x{w} alone  {per_frame['resize/recorded']:8.2f}")
    for case in ("inference", "training"):
        rec, nat = per_frame[f"{case}/recorded"], per_frame[f"{case}/native"]
        print(
            f"  {case:9s} {fh}x{fw} input {rec:8.2f}   {h}x{w} native {nat:8.2f}   "
            f"difference {rec - nat:+.2f} ({100 * (rec - nat) / nat:+.0f}%)"
        )


if __name__ == "__main__":
    main()
