"""What the full-disk guard of ``einexus.io.atomic_h5`` costs: a rectified sequence written through it
against the same file written by h5py on a path (libhdf5's own POSIX driver), in the same run.

The guard routes every libhdf5 write through a Python file object (h5py's ``fileobj`` driver), so that a
failed write never reaches libhdf5; this measures what that indirection adds. Each variant writes the
sequence layout of ``einexus.data.sequence.SequenceWriter`` (events appended in chunks, then frames, depth
and poses) to a temporary folder; the two alternate, and the median of each is printed with its ratio.

Usage (from the repository root)::

    python benchmarks/bench_hdf5_write.py --events 5000000 --frames 180 --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from einexus.data.sequence import SequenceWriter
from einexus.io import atomic_h5

WIDTH, HEIGHT = 346, 260
CHUNK = 1_000_000  # events per append, as the rectifier reads them


def write_sequence(h5: h5py.File, events: int, frames: int) -> None:
    """One sequence file's content, seeded, into an open file."""
    rng = np.random.default_rng(0)
    writer = SequenceWriter(h5, np.eye(3), WIDTH, HEIGHT, {"dataset": "mvsec", "sequence": "bench"})
    t_end = 0.0
    for start in range(0, events, CHUNK):
        n = min(CHUNK, events - start)
        t = t_end + np.sort(rng.random(n)) * 0.1
        t_end = float(t[-1])
        xy = rng.random((2, n), dtype=np.float32) * [[WIDTH - 1], [HEIGHT - 1]]
        writer.append_events(xy[0], xy[1], t, rng.choice(np.array([-1, 1], np.int8), n))
    image_t = np.linspace(0.0, t_end, frames)
    images = rng.integers(0, 256, (frames, HEIGHT, WIDTH), dtype=np.uint8)
    depth = rng.random((frames, HEIGHT, WIDTH), dtype=np.float32)
    writer.finish(images, image_t, depth, image_t, np.tile(np.eye(4), (frames, 1, 1)), image_t)


def on_path(path: Path, events: int, frames: int) -> None:
    with h5py.File(path, "w") as h5:
        write_sequence(h5, events, frames)


def guarded(path: Path, events: int, frames: int) -> None:
    with atomic_h5(path) as h5:
        write_sequence(h5, events, frames)


def time_once(write: Callable[[Path, int, int], None], folder: Path, events: int, frames: int) -> float:
    path = folder / f"{write.__name__}.h5"
    start = time.perf_counter()
    write(path, events, frames)
    seconds = time.perf_counter() - start
    path.unlink()
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=5_000_000)
    parser.add_argument("--frames", type=int, default=180)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    variants = (on_path, guarded)
    times: dict[str, list[float]] = {v.__name__: [] for v in variants}
    with tempfile.TemporaryDirectory(dir=".") as folder:
        for write in variants:  # warm-up: page cache, imports
            time_once(write, Path(folder), min(args.events, CHUNK), 2)
        for _ in range(args.repeats):
            for write in variants:
                times[write.__name__].append(time_once(write, Path(folder), args.events, args.frames))
    base = statistics.median(times["on_path"])
    print(f"{args.events} events, {args.frames} frames of {WIDTH}x{HEIGHT}, median of {args.repeats}")
    print(f"{'writer':<10} {'seconds':>8} {'ratio':>6}")
    for name, values in times.items():
        median = statistics.median(values)
        print(f"{name:<10} {median:>8.3f} {median / base:>6.2f}")


if __name__ == "__main__":
    main()
