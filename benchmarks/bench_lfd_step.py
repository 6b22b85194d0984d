"""Time one LFD training step of the SuperPoint student: L_desc on masked pixels vs. dense upsampling.

``einexus.train.losses.descriptor_loss`` interpolates the 256-d descriptors only at event pixels. The
baseline, written out below, upsamples both whole maps to full resolution first (the literal reading of the
loss). Both are timed in the same run, on one thread, with the same student, batch and mask; the script
prints the median step time of each, their ratio, and exits non-zero if the two losses disagree.

Usage (from the repository root)::

    python benchmarks/bench_lfd_step.py --batch 8 --crop 64 --mask-fraction 0.3 --repeats 5
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from einexus.models.event_extractor import EventExtractor  # noqa: E402
from einexus.models.superpoint import SuperPoint  # noqa: E402
from einexus.train.losses import descriptor_loss, feature_loss, score_loss  # noqa: E402


def dense_descriptor_loss(student: torch.Tensor, teacher: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Baseline: upsample both maps to full resolution, normalise, L1 over channels, mean over the mask."""
    size = mask.shape[-2:]
    up_s = F.normalize(F.interpolate(student, size=size, mode="bilinear", align_corners=False), dim=1)
    up_t = F.normalize(F.interpolate(teacher, size=size, mode="bilinear", align_corners=False), dim=1)
    per_pixel = (up_s - up_t).abs().sum(dim=1, keepdim=True)
    return per_pixel[mask].sum() / mask.sum().clamp(min=1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--crop", type=int, default=64)
    parser.add_argument("--mask-fraction", type=float, default=0.3)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    teacher = SuperPoint().eval()
    student = EventExtractor.for_teacher(teacher, 16)
    optimizer = torch.optim.AdamW(student.parameters())
    events = torch.rand(args.batch, 16, args.crop, args.crop)
    with torch.no_grad():
        target = teacher(torch.rand(args.batch, 1, args.crop, args.crop))
    mask = torch.rand(args.batch, 1, args.crop, args.crop) < args.mask_fraction

    def step(desc_loss) -> float:
        out = student(events)
        loss = (
            feature_loss(out["features"], target["features"])
            + score_loss(out["scores"], target["scores"], mask)
            + desc_loss(out["descriptors"], target["descriptors"], mask)
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return float(loss.detach())

    sparse = lambda s, t, m: descriptor_loss(s, t, m, stride=8)  # noqa: E731
    with torch.no_grad():
        out = student(events)
        a = float(sparse(out["descriptors"], target["descriptors"], mask))
        b = float(dense_descriptor_loss(out["descriptors"], target["descriptors"], mask))
    times = {}
    for name, fn in (
        ("dense upsampling (baseline)", dense_descriptor_loss),
        ("masked pixels (einexus)", sparse),
    ):
        step(fn)  # warm-up
        samples = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            step(fn)
            samples.append(time.perf_counter() - start)
        times[name] = statistics.median(samples)
    base = times["dense upsampling (baseline)"]
    print(f"LFD step, SuperPoint student, batch {args.batch}, {args.crop}px crops, mask {args.mask_fraction}")
    for name, seconds in times.items():
        print(f"  {name:30s} {seconds * 1000:8.1f} ms   ratio {seconds / base:.3f}")
    print(f"  L_desc: masked {a:.6f}, dense {b:.6f}")
    return 0 if abs(a - b) <= 1e-4 * max(1.0, abs(b)) else 1


if __name__ == "__main__":
    sys.exit(main())
