"""Time one LFD training step in float32 and under bfloat16 autocast (``lfd.precision``), same run.

Each student is the `quick` preset's main student of its extractor (SuperPoint: the VGG from scratch;
SiLK and DISK: a copy of the teacher reading the bins), with randomly initialised teachers, so that no
weights file is needed. One step is the forward pass, the full LFD loss against the teacher's outputs, the
backward pass and an AdamW update, on one thread. The two precisions alternate step by step, so that a
machine that slows down in between slows both. The script prints, per student, the median step time of
each precision, their ratio, and the relative difference of the two precisions' losses at the same weights.
With random teachers a loss can be tiny (a teacher-initialised SiLK student on random bins: L_desc 0.008), and
the gap then shows bfloat16's own floor (about 0.03 on L_desc, the L1 distance of two rounded unit
descriptors) rather than a training's: the trained students' final losses differ by under 0.1%.

Usage (from the repository root)::

    python benchmarks/bench_lfd_precision.py --repeats 5
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import copy  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from einexus.models.event_extractor import EventExtractor  # noqa: E402
from einexus.models.registry import new_image_extractor  # noqa: E402
from einexus.models.student_init import teacher_student  # noqa: E402
from einexus.train.losses import lfd_loss  # noqa: E402
from einexus.train.precision import autocast  # noqa: E402

BINS = 16
STUDENTS = {"superpoint": ("random", 64), "silk": ("teacher", 48), "disk": ("teacher", 48)}  # init, crop


def student_for(name: str, init: str) -> tuple[torch.nn.Module, torch.nn.Module]:
    """The frozen (random) teacher and its student, as ``steps.lfd`` builds them for that init."""
    teacher = new_image_extractor(name).eval()
    if init == "teacher":
        return teacher, teacher_student(teacher, BINS)
    return teacher, EventExtractor.for_teacher(teacher, BINS).train()


def time_step(student, optimizer, events, target, mask, precision: str) -> float:
    start = time.perf_counter()
    with autocast(precision):
        loss, _ = lfd_loss(student(events), target, mask)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return time.perf_counter() - start


def loss_gap(student, events, target, mask) -> float:
    """|loss(bfloat16) - loss(float32)| / loss(float32) at the same weights, without a step."""
    with torch.no_grad():
        with autocast("float32"):
            full, _ = lfd_loss(student(events), target, mask)
        with autocast("bfloat16"):
            low, _ = lfd_loss(student(events), target, mask)
    return abs(float(low) - float(full)) / max(abs(float(full)), 1e-12)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--extractors", nargs="+", default=list(STUDENTS), choices=list(STUDENTS))
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--mask-fraction", type=float, default=0.3)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"one LFD step, batch {args.batch}, {BINS} bins, one thread; median of {args.repeats}")
    print(f"{'student':<22} {'crop':>4} {'float32 s':>10} {'bfloat16 s':>11} {'speed-up':>9} {'loss gap':>9}")
    for name in args.extractors:
        init, crop = STUDENTS[name]
        torch.manual_seed(0)
        teacher, student = student_for(name, init)
        events = torch.rand(args.batch, BINS, crop, crop)
        with torch.no_grad():
            target = teacher(torch.rand(args.batch, 1, crop, crop))
        mask = torch.rand(args.batch, 1, crop, crop) < args.mask_fraction
        gap = loss_gap(copy.deepcopy(student).eval(), events, target, mask)
        optimizer = torch.optim.AdamW(student.parameters())
        times: dict[str, list[float]] = {"float32": [], "bfloat16": []}
        for precision in times:  # warm-up: oneDNN picks its kernels on the first call
            time_step(student, optimizer, events, target, mask, precision)
        for _ in range(args.repeats):
            for precision, values in times.items():
                values.append(time_step(student, optimizer, events, target, mask, precision))
        full, low = (statistics.median(times[p]) for p in ("float32", "bfloat16"))
        label = f"{name} ({init})"
        print(f"{label:<22} {crop:>4} {full:>10.3f} {low:>11.3f} {full / low:>8.2f}x {gap:>9.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
