"""How each stage's cost grows with its input: every stage timed at three sizes, one thread, in one run.

The workflow's run time is a sum of per-unit costs (a voxel grid per event window, E_I per frame, E_E per
window, matching and RANSAC per pair, a LightGlue or distillation step per batch, a reconstruction per
frame) times the number of units a preset asks for. This script measures each unit cost at three sizes of
the input that drives it (events, image size, keypoints k, crop) and fits the exponent ``a`` of
``cost ~ size^a`` on a log-log line through the three points, so that a preset's time can be predicted from
the ``quick`` one (``docs/scale.md`` tabulates it). Models are randomly initialised: the cost of a forward
pass does not depend on the weights. It prints one markdown table, with the median of ``--repeats`` timed
calls after one warm-up per size, and each size's cost as a ratio to the smallest size's.

Usage (from the repository root)::

    python benchmarks/bench_scale.py --repeats 3
    python benchmarks/bench_scale.py --stages lightglue,ransac --repeats 5
    python benchmarks/bench_scale.py --stages "training step" --profile 8 --size 2

``--profile N`` replaces the timing table: after one warm-up, each chosen stage runs twice under
``torch.profiler`` at one of its sizes (``--size``, 1 to 3, default 1: the smallest), and the N operators
with the most self CPU time are printed with their share of the total. It shows whether a stage is bound
by its arithmetic (matrix products, convolutions) or by something a change of code could remove.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.profiler import ProfilerActivity, profile  # noqa: E402

from einexus.events import voxel_grid  # noqa: E402
from einexus.features import (  # noqa: E402
    DetectionConfig,
    Features,
    MatcherConfig,
    extract_features,
    image_features,
    model_outputs,
)
from einexus.metrics import estimate_relative_pose  # noqa: E402
from einexus.models.event_extractor import EventExtractor  # noqa: E402
from einexus.models.lightglue import LightGlueMatcher, layer_outputs, new_lightglue  # noqa: E402
from einexus.models.reconstruction import build_reconstructor  # noqa: E402
from einexus.models.registry import new_image_extractor  # noqa: E402
from einexus.train.lightglue_loss import lightglue_loss  # noqa: E402
from einexus.train.losses import lfd_loss  # noqa: E402
from einexus.train.reconstruction import window_loss  # noqa: E402

IMAGE_SIZES = ((173, 130), (346, 260), (692, 520))  # (width, height): half, MVSEC's DAVIS346, double
KEYPOINTS = (256, 512, 1024)
EVENTS = (100_000, 1_000_000, 10_000_000)
CROPS = (32, 64, 128)
DETECTION = DetectionConfig(k=1024, border=4, nms_radius=4)
STUDENT_WIDTHS = {  # (stage_channels, detector_channels), as config.yaml's lfd.student
    "quick": ((32, 32, 64), 64),
    "paper": ((64, 64, 128), 256),
}


@dataclass(frozen=True)
class Stage:
    """One unit of work: ``prepare(size)`` builds its inputs once and returns the call to time."""

    name: str
    unit: str
    size_label: str
    sizes: tuple
    measure: Callable[[object], float]  # the size as one number, for the exponent (pixels, events, k)
    prepare: Callable[[object], Callable[[], object]]


def median_seconds(call: Callable[[], object], repeats: int) -> float:
    call()  # warm-up: first-call allocations, lazy initialisation, numba compilation
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def exponent(sizes: list[float], seconds: list[float]) -> float:
    """The least-squares slope of log(seconds) on log(size)."""
    return float(np.polyfit(np.log(sizes), np.log(seconds), 1)[0])


def random_events(n: int, width: int = 346, height: int = 260) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(0)
    x = rng.integers(0, width, n).astype(np.uint16)
    y = rng.integers(0, height, n).astype(np.uint16)
    t = np.sort(rng.uniform(0.0, 0.4, n))
    p = rng.integers(0, 2, n).astype(np.int8) * 2 - 1
    return x, y, t, p


def random_features(k: int, size: tuple[int, int], dim: int, seed: int) -> Features:
    rng = np.random.default_rng(seed)
    keypoints = rng.uniform(0, size, (k, 2)).astype(np.float32)
    desc = rng.normal(size=(k, dim)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    return Features(keypoints, np.ones(k, np.float32), desc)


def prepare_voxel(n: int) -> Callable[[], object]:
    x, y, t, p = random_events(n)
    return lambda: voxel_grid(x, y, t, p, 16, 260, 346)


def prepare_teacher(name: str) -> Callable[[tuple[int, int]], Callable[[], object]]:
    model = new_image_extractor(name).eval()

    def prepare(size: tuple[int, int]) -> Callable[[], object]:
        frame = np.random.default_rng(0).integers(0, 256, (size[1], size[0])).astype(np.uint8)
        return lambda: image_features(model, frame, DETECTION)

    return prepare


def prepare_student(teacher: str, widths: str) -> Callable[[tuple[int, int]], Callable[[], object]]:
    stages, detector = STUDENT_WIDTHS[widths]
    extractor = new_image_extractor(teacher)
    kwargs = {} if teacher == "superpoint" else {"stage_channels": stages, "detector_channels": detector}
    model = EventExtractor.for_teacher(extractor, 16, **kwargs).eval()

    def prepare(size: tuple[int, int]) -> Callable[[], object]:
        x = torch.randn(1, 16, size[1], size[0])
        stride = int(model.stride)
        return lambda: extract_features(model_outputs(model, x), stride, DETECTION.k, 4, 4)

    return prepare


def prepare_mnn_ransac(k: int) -> Callable[[], object]:
    """Dual-softmax MNN on k keypoints per side, then essential-matrix RANSAC on a scene whose correct
    matches are a third of them (the rest uniform outliers), as on a typical test pair."""
    size = (346, 260)
    f0, f1 = random_features(k, size, 256, 0), random_features(k, size, 256, 1)
    rng = np.random.default_rng(2)
    K = np.array([[226.0, 0.0, 173.0], [0.0, 226.0, 130.0], [0.0, 0.0, 1.0]])
    n = k // 2
    points = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(3, 8, n)]
    p0 = (K @ points.T).T
    p1 = (K @ (points + [0.3, 0.0, 0.0]).T).T
    p0, p1 = p0[:, :2] / p0[:, 2:], p1[:, :2] / p1[:, 2:]
    outliers = int(n * 2 / 3)
    p1[:outliers] = rng.uniform(0, size, (outliers, 2))
    p0 += rng.normal(0.0, 0.5, p0.shape)
    matcher = MatcherConfig()

    def call() -> object:
        matcher.match(f0, f1)
        return estimate_relative_pose(p0, p1, K, K)

    return call


def prepare_lightglue(k: int) -> Callable[[], object]:
    size = (346, 260)
    matcher = LightGlueMatcher(new_lightglue(128), "bench", size)
    f0, f1 = random_features(k, size, 128, 0), random_features(k, size, 128, 1)
    return lambda: matcher.match(f0, f1)


def optimiser_step(
    optimizer: torch.optim.Optimizer, loss_of: Callable[[], torch.Tensor]
) -> Callable[[], object]:
    """The call a training stage times: its loss, the backward pass and one optimiser step."""

    def step() -> object:
        loss = loss_of()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return loss

    return step


def prepare_lightglue_step(k: int, batch: int = 4) -> Callable[[], object]:
    torch.manual_seed(0)
    model = new_lightglue(128).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    size = torch.tensor([[346.0, 260.0]] * batch)
    kpts0, kpts1 = torch.rand(batch, k, 2) * size[:, None], torch.rand(batch, k, 2) * size[:, None]
    desc0, desc1 = torch.randn(batch, k, 128), torch.randn(batch, k, 128)
    gt0 = torch.randint(-1, k, (batch, k))
    gt1 = torch.full((batch, k), -1)
    valid = torch.ones(batch, k, dtype=torch.bool)

    def loss_of() -> torch.Tensor:
        outputs = layer_outputs(model, kpts0, kpts1, desc0, desc1, size, size)
        return lightglue_loss(outputs, gt0, gt1, valid, valid)["total"]

    return optimiser_step(optimizer, loss_of)


def prepare_reconstruction(name: str) -> Callable[[tuple[int, int]], Callable[[], object]]:
    model = build_reconstructor(name).eval()

    def prepare(size: tuple[int, int]) -> Callable[[], object]:
        voxel = torch.randn(1, model.num_bins, size[1], size[0])
        state: list = [None]

        def call() -> object:
            with torch.inference_mode():
                _, state[0] = model(voxel, state[0])

        return call

    return prepare


def prepare_reconstruction_step(
    name: str, batch: int = 2, window: int = 8
) -> Callable[[int], Callable[[], object]]:
    """One training step of a video reconstructor, as ``train_reconstruction`` takes it: ``window`` frame
    intervals of a ``crop``-px crop per sample, L1 + temporal loss, backward, Adam (the quick preset's
    batch 2 and 8 intervals)."""

    def prepare(crop: int) -> Callable[[], object]:
        torch.manual_seed(0)
        model = build_reconstructor(name).train()
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
        voxels = torch.randn(batch, window, model.num_bins, crop, crop)
        frames = torch.rand(batch, window, 1, crop, crop)

        return optimiser_step(optimizer, lambda: window_loss(model, voxels, frames, "l1", 1.0)["total"])

    return prepare


def prepare_lfd_step(teacher_name: str, batch: int = 8) -> Callable[[int], Callable[[], object]]:
    """One distillation step (forward, the three losses, backward, AdamW) at the quick preset's widths."""
    teacher = new_image_extractor(teacher_name).eval()
    stages, detector = STUDENT_WIDTHS["quick"]
    kwargs = {} if teacher_name == "superpoint" else {"stage_channels": stages, "detector_channels": detector}

    def prepare(crop: int) -> Callable[[], object]:
        torch.manual_seed(0)
        student = EventExtractor.for_teacher(teacher, 16, **kwargs)
        optimizer = torch.optim.AdamW(student.parameters())
        events = torch.rand(batch, 16, crop, crop)
        with torch.no_grad():
            target = teacher(torch.rand(batch, 1, crop, crop))
        mask = torch.rand(batch, 1, crop, crop) < 0.3

        return optimiser_step(optimizer, lambda: lfd_loss(student(events), target, mask)[0])

    return prepare


def pixels(size: tuple[int, int]) -> float:
    return float(size[0] * size[1])


def crop_pixels(crop: int) -> float:
    return float(crop * crop)


def stages() -> list[Stage]:
    image = "image (w x h)"
    return [
        Stage("voxel grid, 16 bins, 346x260", "window", "events", EVENTS, float, prepare_voxel),
        *(
            Stage(f"E_I {name} + detection", "frame", image, IMAGE_SIZES, pixels, prepare_teacher(name))
            for name in ("superpoint", "silk", "disk")
        ),
        Stage(
            "E_E SuperPoint student",
            "window",
            image,
            IMAGE_SIZES,
            pixels,
            prepare_student("superpoint", "paper"),
        ),
        *(
            Stage(
                f"E_E {name} student, {w} widths",
                "window",
                image,
                IMAGE_SIZES,
                pixels,
                prepare_student(name, w),
            )
            for name in ("silk", "disk")
            for w in ("quick", "paper")
        ),
        Stage("MNN + essential RANSAC", "pair", "k", KEYPOINTS, float, prepare_mnn_ransac),
        Stage("LightGlue inference", "pair", "k", KEYPOINTS, float, prepare_lightglue),
        Stage("LightGlue training step, batch 4", "step", "k", KEYPOINTS, float, prepare_lightglue_step),
        *(
            Stage(f"reconstruction {name}", "frame", image, IMAGE_SIZES, pixels, prepare_reconstruction(name))
            for name in ("e2vid_plus", "hypere2vid", "firenet")
        ),
        *(
            Stage(
                f"reconstruction training step {name}, batch 2 x 8 intervals",
                "step",
                "crop",
                CROPS,
                crop_pixels,
                prepare_reconstruction_step(name),
            )
            for name in ("e2vid_plus", "hypere2vid")
        ),
        *(
            Stage(
                f"LFD step {name} student, batch 8",
                "step",
                "crop",
                CROPS,
                crop_pixels,
                prepare_lfd_step(name),
            )
            for name in ("superpoint", "silk")
        ),
    ]


def label(size: object) -> str:
    if isinstance(size, tuple):
        return "x".join(map(str, size))
    return f"{size:,}"


def print_profile(stage: Stage, top: int, size: object) -> None:
    """The ``top`` operators of two calls of the stage at ``size``, by self CPU time (module docstring)."""
    call = stage.prepare(size)
    call()  # warm-up, as for the timings
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        call()
        call()
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in events)
    print(f"\n{stage.name}, {stage.size_label} {label(size)}: {total / 2e6:.3f} s per call")
    print("| operator | calls per call | self CPU share |")
    print("|---|---:|---:|")
    for event in events[:top]:
        print(f"| {event.key} | {event.count // 2} | {100 * event.self_cpu_time_total / total:.1f}% |")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--stages", default="", help="comma-separated words; a stage runs if its name has one"
    )
    parser.add_argument(
        "--profile", type=int, default=0, metavar="N", help="print each stage's top N operators instead"
    )
    parser.add_argument("--size", type=int, default=1, choices=(1, 2, 3), help="which size --profile runs")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    if args.profile < 0:
        parser.error("--profile must be 0 (time the stages) or more")
    torch.set_num_threads(1)
    wanted = [w.strip().lower() for w in args.stages.split(",") if w.strip()]
    chosen = [s for s in stages() if not wanted or any(w in s.name.lower() for w in wanted)]
    if not chosen:
        parser.error(f"no stage matches {args.stages!r}")
    if args.profile:
        print(f"torch {torch.__version__}, 1 thread, profiled with torch.profiler")
        for stage in chosen:
            print_profile(stage, args.profile, stage.sizes[args.size - 1])
        return 0
    print(f"torch {torch.__version__}, 1 thread, median of {args.repeats} after one warm-up")
    print("| stage | unit | size | s at size 1 | s at size 2 | s at size 3 | ratios | exponent |")
    print("|---|---|---|---:|---:|---:|---|---:|")
    for stage in chosen:
        seconds = [median_seconds(stage.prepare(size), args.repeats) for size in stage.sizes]
        ratios = " / ".join(f"{s / seconds[0]:.2f}" for s in seconds)
        slope = exponent([stage.measure(size) for size in stage.sizes], seconds)
        sizes = ", ".join(label(size) for size in stage.sizes)
        cells = " | ".join(f"{s:.4f}" for s in seconds)
        row = [stage.name, stage.unit, f"{stage.size_label}: {sizes}", cells, ratios, f"{slope:.2f}"]
        print(f"| {' | '.join(row)} |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
