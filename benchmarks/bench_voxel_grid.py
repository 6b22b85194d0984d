"""Time ``einexus.events.voxel_grid`` against the torch reference in the same run, single-threaded.

Both run on one thread so the ratio compares algorithms, not core counts: the BLAS/OpenMP/numba
thread variables are set to 1 *before* numpy, numba and torch are imported (they read them at import),
and ``torch.set_num_threads(1)`` is called. The voxel grid itself uses no BLAS; the variables only
stop a threaded library from skewing either side.

Usage (from the repository root)::

    python benchmarks/bench_voxel_grid.py --events 1000000 --bins 16 --height 260 --width 346 --repeats 5

Prints a table (implementation, median ms, ratio vs reference) with the published peers that are
installed (tonic, evlib: ``pip install -e .[bench]``) and the floor of copying the input, then the other
einexus representations of the same events (event stack, time surface, event mask, count image), and exits
non-zero if ours and the reference disagree beyond ``--atol``. ``--sweep`` adds how ours and the reference
grow with the event count (10k to 10M) and the number of bins. On a shared machine, ``--rounds N`` times
everything N times, interleaved, and keeps each one's best median; the header shows the load average.
"""

from __future__ import annotations

import os

_THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "NUMBA_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "POLARS_MAX_THREADS",
)
for _var in _THREAD_VARIABLES:
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.reference_voxel import reference_voxel_grid  # noqa: E402
from einexus.events import event_count_image, event_mask, event_stack, time_surface, voxel_grid  # noqa: E402

Case = tuple[str, Callable[[], object]]


def make_events(n: int, height: int, width: int, seed: int) -> tuple[np.ndarray, ...]:
    """Seeded uniform events over the sensor (float coordinates, sorted t over 50 ms, p = +-1)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.5, width - 0.5, n).astype(np.float32)
    y = rng.uniform(-0.5, height - 0.5, n).astype(np.float32)
    t = 1_000.0 + np.sort(rng.uniform(0.0, 0.05, n))
    p = rng.choice(np.array([-1, 1], dtype=np.int8), n)
    return x, y, t, p


def median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    """One warm-up call, then the median wall time of ``repeats`` calls, in milliseconds."""
    out = fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3, out


def best_medians(cases: list[Case], repeats: int, rounds: int) -> list[tuple[str, float]]:
    """Each case's best median over ``rounds`` interleaved rounds (load slows a round, never speeds it)."""
    best = [float("inf")] * len(cases)
    for _ in range(rounds):
        for i, (_, fn) in enumerate(cases):
            best[i] = min(best[i], median_ms(fn, repeats)[0])
    return [(name, ms) for (name, _), ms in zip(cases, best, strict=True)]


def peer_functions(
    x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray, bins: int, height: int, width: int
) -> list[Case]:
    """The published peers that are installed (``pip install -e .[bench]``), each on its own input format.

    Both interpolate in time only (tonic) or return sparse contributions (evlib), so they are timed, not
    compared for equality; converting our arrays to their formats is done once, outside the timing.
    """
    peers: list[Case] = []
    try:
        import tonic.functional as tonic_functional
    except ImportError:
        print("tonic is not installed: skipped (pip install -e .[bench])")
    else:
        events = np.zeros(len(x), dtype=[("x", "<i8"), ("y", "<i8"), ("t", "<f8"), ("p", "<i8")])
        events["x"], events["y"] = np.clip(np.rint(x), 0, width - 1), np.clip(np.rint(y), 0, height - 1)
        events["t"], events["p"] = (t - t[0]) * 1e6, p > 0
        peers.append(
            ("tonic to_voxel_grid_numpy (t only)",
             lambda: tonic_functional.to_voxel_grid_numpy(events, (width, height, 2), bins))
        )  # fmt: skip
    try:
        import evlib.representations as evlib_representations
        import polars as pl
    except ImportError:
        print("evlib is not installed: skipped (pip install -e .[bench])")
    else:
        frame = pl.DataFrame(
            {
                "t": pl.Series(np.rint((t - t[0]) * 1e6).astype(np.int64)).cast(pl.Duration("us")),
                "x": np.clip(np.rint(x), 0, width - 1).astype(np.int16),
                "y": np.clip(np.rint(y), 0, height - 1).astype(np.int16),
                "polarity": p.astype(np.int8),
            }
        )
        peers.append(
            ("evlib create_voxel_grid",
             lambda: evlib_representations.create_voxel_grid(frame, height, width, bins, engine="in-memory"))
        )  # fmt: skip
    return peers


def other_representations(
    x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray, bins: int, height: int, width: int
) -> list[Case]:
    """The other einexus tensors of the same events, at the bin count and sensor size of the voxel grid."""
    return [
        (f"event_stack ({bins} slices)", lambda: event_stack(x, y, t, p, bins, height, width)),
        ("time_surface (2 channels)", lambda: time_surface(x, y, t, p, height, width)),
        (f"time_surface ({bins} channels)", lambda: time_surface(x, y, t, p, height, width, num_bins=bins)),
        ("event_mask", lambda: event_mask(x, y, height, width)),
        ("event_mask (authors' quirk)", lambda: event_mask(x, y, height, width, authors_quirk=True)),
        ("event_count_image", lambda: event_count_image(x, y, p, height, width)),
    ]


def print_rows(rows: list[tuple[str, float]], baseline_ms: float, baseline: str = "ref") -> None:
    width = max(len(name) for name, _ in rows)
    print(f"{'implementation':<{width}}  {'median ms':>10}  {'ratio vs ' + baseline:>12}")
    for name, ms in rows:
        print(f"{name:<{width}}  {ms:>10.1f}  {ms / baseline_ms:>12.3f}")


def sweep(args: argparse.Namespace) -> None:
    """How ours and the reference grow with the event count (at ``--bins``) and with the bins (at 1M)."""
    print(f"{'events':>10}  {'bins':>4}  {'ours ms':>9}  {'reference ms':>12}  {'ratio':>6}")
    settings = [(n, args.bins) for n in (10_000, 100_000, 1_000_000, 10_000_000)]
    settings += [(1_000_000, b) for b in (5, 10, 32) if b != args.bins]
    for n, bins in settings:
        x, y, t, p = make_events(n, args.height, args.width, args.seed)
        shape = (bins, args.height, args.width)
        cases: list[Case] = [
            ("ours", lambda: voxel_grid(x, y, t, p, *shape)),  # noqa: B023
            ("reference", lambda: reference_voxel_grid(x, y, t, p, *shape)),  # noqa: B023
        ]
        (_, ours_ms), (_, ref_ms) = best_medians(cases, args.repeats, args.rounds)
        print(f"{n:>10}  {bins:>4}  {ours_ms:>9.1f}  {ref_ms:>12.1f}  {ours_ms / ref_ms:>6.3f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=1_000_000)
    parser.add_argument("--bins", type=int, default=16)
    parser.add_argument("--height", type=int, default=260)
    parser.add_argument("--width", type=int, default=346)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=1, help="repeat all, interleaved; keep best medians")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--atol", type=float, default=1e-4)
    parser.add_argument("--no-normalize", dest="normalize", action="store_false")
    parser.add_argument("--sweep", action="store_true", help="also time 10k-10M events and other bin counts")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    x, y, t, p = make_events(args.events, args.height, args.width, args.seed)
    shape = (args.bins, args.height, args.width)
    ref = reference_voxel_grid(x, y, t, p, *shape, normalize=args.normalize)
    ours = voxel_grid(x, y, t, p, *shape, normalize=args.normalize)
    agree = bool(np.allclose(ours, ref, rtol=0, atol=args.atol))
    max_diff = float(np.abs(ours.astype(np.float64) - ref).max())

    print(
        f"voxel grid: {args.events} events -> {args.bins}x{args.height}x{args.width}, "
        f"normalize={args.normalize}, median of {args.repeats} after 1 warm-up, best of {args.rounds} "
        f"round(s), 1 thread, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
        f"(numpy {np.__version__}, torch {torch.__version__}, {platform.processor() or platform.machine()})"
    )
    norm = args.normalize
    cases: list[Case] = [
        (
            "reference (torch index_put_, 8 corners)",
            lambda: reference_voxel_grid(x, y, t, p, *shape, normalize=norm),
        ),
        ("einexus.events.voxel_grid (numba)", lambda: voxel_grid(x, y, t, p, *shape, normalize=norm)),
        *peer_functions(x, y, t, p, *shape),
        ("copy of the input arrays (floor)", lambda: [a.copy() for a in (x, y, t, p)]),
    ]
    others = other_representations(x, y, t, p, *shape)
    rows = best_medians(cases + others, args.repeats, args.rounds)
    print_rows(rows[: len(cases)], rows[0][1])
    print(f"outputs agree (atol={args.atol:g}): {agree}; max |diff| = {max_diff:.2e}")
    print(f"\nother einexus representations of the same {args.events} events:")
    print_rows(rows[len(cases) :], rows[1][1], baseline="voxel")
    if args.sweep:
        sweep(args)
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
