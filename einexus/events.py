"""Event representations: turn a window of events into dense tensors a network can take.

Every function is vectorised numpy, or (the voxel grid's trilinear scatter) one compiled numba pass: no
Python loop over events, so a 1M-event window costs milliseconds to tens of milliseconds, not seconds.

Conventions shared by all functions:

* ``x``, ``y`` are float pixel coordinates (float32; may be non-integer after rectification).
  Pixel centres sit at integer coordinates, so pixel ``i`` covers ``[i - 0.5, i + 0.5)``.
* ``t`` is float64 seconds, normally in time order (as event cameras write them; unsorted input
  still gives the right tensors). The window is ``(t[0], t[-1])`` (first and last event time, as
  in the EI-Nexus / DSEC code) unless ``t_range=(t0, t1)`` is given.
* ``p`` is polarity in ``{-1, +1}``. The authors' code assumes ``{0, 1}`` in places; a ``0`` here is
  rejected rather than silently counted as a negative (or as nothing).
* Empty windows, single events and ``t0 == t1`` give finite tensors; contributions that fall
  outside the ``(num_bins, height, width)`` grid are dropped.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from einexus.errors import EinexusError

__all__ = [
    "REPRESENTATIONS",
    "event_count_image",
    "event_mask",
    "event_stack",
    "represent",
    "time_surface",
    "voxel_grid",
]

ArrayLike = npt.ArrayLike
F32 = npt.NDArray[np.float32]

# --------------------------------------------------------------------------- input checks


def _events(
    x: ArrayLike, y: ArrayLike, t: ArrayLike | None, p: ArrayLike | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Coerce to 1-D arrays (float32 x/y, float64 t) and check lengths and polarity once, up front."""
    xa = np.asarray(x, dtype=np.float32)
    ya = np.asarray(y, dtype=np.float32)
    ta = None if t is None else np.asarray(t, dtype=np.float64)
    pa = None if p is None else np.asarray(p)
    named = {"x": xa, "y": ya, "t": ta, "p": pa}
    for name, arr in named.items():
        if arr is not None and arr.ndim != 1:
            raise EinexusError(f"event array '{name}' must be 1-D, got shape {arr.shape}")
    lengths = {name: arr.shape[0] for name, arr in named.items() if arr is not None}
    if len(set(lengths.values())) > 1:
        shown = ", ".join(f"{k}={v}" for k, v in lengths.items())
        raise EinexusError(f"event arrays differ in length: {shown}")
    if pa is not None and pa.size and bool(np.any((pa != 1) & (pa != -1))):
        raise EinexusError("polarity p must be -1 or +1 (for 0/1 polarities pass 2*p - 1)")
    return xa, ya, ta, pa


def _check_shape(num_bins: int | None, height: int, width: int) -> None:
    """Reject non-positive sizes with one line instead of a numpy broadcasting traceback."""
    sizes = {"height": height, "width": width}
    if num_bins is not None:
        sizes["num_bins"] = num_bins
    for name, value in sizes.items():
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise EinexusError(f"{name} must be a positive integer, got {value!r}")


def _window(t: np.ndarray, t_range: tuple[float, float] | None) -> tuple[float, float]:
    """Window bounds: explicit ``t_range`` or first/last event time (the authors' choice)."""
    if t_range is not None:
        t0, t1 = float(t_range[0]), float(t_range[1])
        if not (np.isfinite(t0) and np.isfinite(t1)) or t1 < t0:
            raise EinexusError(f"t_range must be finite with t0 <= t1, got {t_range!r}")
        return t0, t1
    return float(t[0]), float(t[-1])


def _pixel_keys(
    x: np.ndarray,
    y: np.ndarray,
    height: int,
    width: int,
    t: np.ndarray | None = None,
    window: tuple[float, float] = (0.0, 0.0),
    n_slices: int = 1,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Flat ``slice * H*W + row * W + col`` of each kept event, and the keep mask (None: all kept).

    The pixel is the one containing the event (round half up: pixel ``i`` covers
    ``[i - 0.5, i + 0.5)``). With ``t``, ``[t0, t1]`` is cut into ``n_slices`` equal slices;
    ``t == t1`` goes to the last one and ``t0 == t1`` puts every in-window event in slice 0.
    Events off the sensor, outside the window, or with NaN coordinates/times are dropped; the
    masks are only built when the extrema show that something must go (rarely, in practice).
    """
    xi = np.floor(x + np.float32(0.5))
    yi = np.floor(y + np.float32(0.5))
    masks = []
    for v, hi in ((xi, width), (yi, height)):
        if v.size and not (v.min() >= 0 and v.max() < hi):
            masks.append((v >= 0) & (v < hi))
    t0, t1 = window
    if t is not None and t.size and not (t.min() >= t0 and t.max() <= t1):
        masks.append((t >= t0) & (t <= t1))
    keep = np.logical_and.reduce(masks) if masks else None
    if keep is not None:
        xi, yi = xi[keep], yi[keep]
        t = None if t is None else t[keep]
    key = yi.astype(np.intp)
    key *= width
    key += xi.astype(np.intp)
    if t is not None and n_slices > 1 and t1 > t0:
        s = np.floor((t - t0) / (t1 - t0) * n_slices).astype(np.intp)
        np.minimum(s, n_slices - 1, out=s)
        s *= height * width
        key += s
    return key, keep


def _kept(a: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
    """``a`` restricted to the events ``_pixel_keys`` kept."""
    return a if keep is None else a[keep]


# --------------------------------------------------------------------------- voxel grid


def voxel_grid(
    x: ArrayLike,
    y: ArrayLike,
    t: ArrayLike,
    p: ArrayLike,
    num_bins: int,
    height: int,
    width: int,
    normalize: bool = True,
    t_range: tuple[float, float] | None = None,
) -> F32:
    """Trilinear voxel grid ``(num_bins, H, W)`` float32, the EI-Nexus event input.

    Each event adds its polarity, split bilinearly over the 4 pixels around ``(x, y)`` and linearly
    over the 2 bins around ``tn = (t - t0) / (t1 - t0) * (num_bins - 1)``; this keeps sub-pixel and
    sub-bin timing that nearest-neighbour binning throws away. ``num_bins == 1`` or ``t0 == t1``
    puts all time weight on bin 0. ``t_range`` only sets the normalisation; an event outside it
    keeps whatever part of its weight still lands on a bin. Events need not be time-sorted
    (sorted input, the normal case, is just more cache-friendly).

    With ``normalize``, the non-zero cells are shifted to mean 0 and scaled to std 1 (unbiased
    std, as ``torch.std`` in the authors' code); empty cells stay 0. If the std is 0 or undefined
    (one non-zero cell) only the mean is subtracted, so the result is always finite.
    """
    _check_shape(num_bins, height, width)
    xa, ya, ta, pa = _events(x, y, t, p)
    assert ta is not None and pa is not None
    grid = np.zeros((num_bins, height, width), dtype=np.float32)
    if xa.size == 0:
        return grid

    t0, t1 = _window(ta, t_range)
    if num_bins == 1 or t1 <= t0:
        tn = np.zeros(ta.shape, dtype=np.float64)
    else:  # this order maps t0 -> 0 and t1 -> num_bins - 1 exactly: no stray 1e-16 weights
        tn = np.subtract(ta, t0)
        tn /= t1 - t0
        tn *= num_bins - 1

    # Keep events with at least one corner on the grid: floor(x) in [-1, W-1] etc. Done on floats
    # so NaNs drop out too; skipped when the extrema show every event is in (the usual case).
    masks = [
        m for m in (_in_range(xa, width), _in_range(ya, height), _in_range(tn, num_bins)) if m is not None
    ]
    if masks:
        keep = np.logical_and.reduce(masks)
        xa, ya, tn, pa = xa[keep], ya[keep], tn[keep], pa[keep]
        if xa.size == 0:
            return grid

    # The grid is padded by one cell on every side (one slab before and after in time), so corners at -1
    # or at W/H/num_bins land in padding instead of needing eight bounds checks; it is cropped below.
    hp, wp = height + 2, width + 2
    slab = hp * wp
    acc = np.zeros((num_bins + 2) * slab, dtype=np.float64)
    _splat_trilinear(acc, xa, ya, tn, pa.astype(np.float64, copy=False), wp, slab, num_bins > 1)
    grid[...] = acc.reshape(num_bins + 2, hp, wp)[1:-1, 1:-1, 1:-1]

    if normalize:
        _normalize_nonzero(grid)
    return grid


def _in_range(v: np.ndarray, hi: int) -> np.ndarray | None:
    """Mask of ``-1 <= v < hi`` (a corner can still land on the grid), or None if all are in."""
    if v.min() >= -1 and v.max() < hi:
        return None
    return (v >= -1) & (v < hi)


@numba.njit(cache=True, nogil=True)
def _splat_trilinear(
    acc: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    tn: np.ndarray,
    p: np.ndarray,
    wp: int,
    slab: int,
    upper: bool,
) -> None:  # pragma: no cover - compiled; covered through voxel_grid
    """Add each event's 8 trilinear corners (``tn`` in bin units) into the padded flat ``acc``, in place.

    One compiled pass over the events, where a numpy formulation needs ~15 array passes and eight scattered
    ``np.add.at`` calls (``benchmarks/bench_voxel_grid.py`` times it against the torch reference).
    Accumulation is float64, so that many small weights on one cell do not lose precision.
    """
    for i in range(x.shape[0]):
        x0 = np.floor(x[i])
        y0 = np.floor(y[i])
        t0 = np.floor(tn[i])
        fx = np.float64(x[i] - x0)  # exact in float32, then widened
        fy = np.float64(y[i] - y0)
        ft = tn[i] - t0
        base = int(t0) * slab + int(y0) * wp + int(x0) + slab + wp + 1
        w_hi = p[i] * ft
        for step in range(2 if upper else 1):
            wt = w_hi if step else p[i] - w_hi  # p * ft, p * (1 - ft)
            off = base + step * slab
            wy_hi = wt * fy
            wy_lo = wt - wy_hi
            wx_hi = wy_lo * fx
            acc[off] += wy_lo - wx_hi
            acc[off + 1] += wx_hi
            wx_hi = wy_hi * fx
            acc[off + wp] += wy_hi - wx_hi
            acc[off + wp + 1] += wx_hi


def _normalize_nonzero(grid: np.ndarray) -> None:
    """In place: mean/std-normalise only the non-zero cells, as the EI-Nexus code does.

    Whole-array passes (no boolean gather/scatter) with float64 sums: about twice as fast.
    """
    nonzero = grid != 0
    count = int(np.count_nonzero(nonzero))
    if count == 0:
        return
    mean = grid.sum(dtype=np.float64) / count
    np.subtract(grid, np.float32(mean), out=grid, where=nonzero)  # empty cells stay exactly +0
    if count > 1:
        std = float(np.sqrt(np.square(grid).sum(dtype=np.float64) / (count - 1)))
        if std > 0 and np.isfinite(std):
            grid *= np.float32(1.0 / std)


# --------------------------------------------------------------------------- other tensors


def event_stack(
    x: ArrayLike,
    y: ArrayLike,
    t: ArrayLike,
    p: ArrayLike,
    num_bins: int,
    height: int,
    width: int,
    t_range: tuple[float, float] | None = None,
) -> F32:
    """Event stack ``(num_bins, H, W)`` float32: polarity summed per nearest pixel in equal time slices.

    The no-interpolation baseline to the voxel grid: slice ``k`` holds events with
    ``t0 + k*dt <= t < t0 + (k+1)*dt`` (the last slice also takes ``t == t1``); events outside
    ``[t0, t1]`` or off the sensor are dropped.
    """
    _check_shape(num_bins, height, width)
    xa, ya, ta, pa = _events(x, y, t, p)
    assert ta is not None and pa is not None
    if xa.size == 0:
        return np.zeros((num_bins, height, width), dtype=np.float32)
    window = _window(ta, t_range)
    key, keep = _pixel_keys(xa, ya, height, width, ta, window, num_bins)
    sums = np.bincount(key, weights=_kept(pa, keep), minlength=num_bins * height * width)
    return sums.astype(np.float32).reshape(num_bins, height, width)


def time_surface(
    x: ArrayLike,
    y: ArrayLike,
    t: ArrayLike,
    p: ArrayLike,
    height: int,
    width: int,
    tau: float | None = None,
    num_bins: int = 2,
    t_range: tuple[float, float] | None = None,
) -> F32:
    """Exponential time surface ``(num_bins, H, W)`` float32: how recently each pixel fired.

    Definition: the window ``[t0, t1]`` is cut into ``S`` equal slices; in each slice, for each
    polarity, a pixel's value is ``exp(-(t_ref - t_last) / tau)`` where ``t_last`` is the latest
    event of that polarity at that pixel in the slice and ``t_ref`` is the slice end; pixels with no
    such event are 0. ``tau`` defaults to slice length / 3 (the slice's oldest event gets
    ``exp(-3) ~ 0.05``). Channels are ``[pos_0, neg_0, pos_1, neg_1, ...]``, so ``num_bins`` must be
    even (``S = num_bins // 2``; the default 2 is one slice), or 1 for a single polarity-blind
    channel. ``p == -1`` always goes to the negative channel (the authors' code assumes 0/1).

    Events outside ``[t0, t1]`` or off the sensor are dropped; ``t0 == t1`` gives 1 at every pixel
    that fired. The per-pixel latest time uses ``np.maximum.at``, which is exact whatever the event
    order (unlike ``last[idx] = t``, whose order for repeated indices numpy does not promise) and,
    since numpy 1.25, about as fast as a bincount.
    """
    _check_shape(num_bins, height, width)
    if num_bins != 1 and num_bins % 2:
        raise EinexusError(
            f"time_surface needs num_bins = 1 or an even number (pos/neg pairs), got {num_bins}"
        )
    if tau is not None and not (np.isfinite(tau) and tau > 0):
        raise EinexusError(f"time_surface tau must be a positive number of seconds, got {tau!r}")
    xa, ya, ta, pa = _events(x, y, t, p)
    assert ta is not None and pa is not None
    out = np.zeros((num_bins, height, width), dtype=np.float32)
    if xa.size == 0:
        return out

    t0, t1 = _window(ta, t_range)
    n_slices = max(num_bins // 2, 1)
    hw = height * width
    key, keep = _pixel_keys(xa, ya, height, width, ta, (t0, t1), n_slices)
    if num_bins > 1:  # slice-major key -> channel 2*slice (+1 for negative polarity)
        key += (key // hw) * hw
        key += (_kept(pa, keep) < 0) * hw
    last = np.full(num_bins * hw, -np.inf)
    np.maximum.at(last, key, _kept(ta, keep))

    # Unfired cells keep -inf, so their age is +inf and exp gives exactly 0: no masks needed.
    slice_len = (t1 - t0) / n_slices
    t_ref = t0 + (np.arange(num_bins) // (2 if num_bins > 1 else 1) + 1) * slice_len  # slice ends
    age = np.subtract(t_ref[:, None], last.reshape(num_bins, hw))
    np.maximum(age, 0.0, out=age)  # >= 0 up to rounding of t_ref
    decay = tau if tau is not None else slice_len / 3.0
    if decay > 0:
        age /= -decay  # inf / -decay = -inf -> exp 0; never 0 * inf, even for a tiny tau
        np.exp(age.astype(np.float32), out=out.reshape(num_bins, hw))
    else:  # zero-length window: every event is at t_ref
        out.reshape(num_bins, hw)[...] = np.isfinite(age)
    return out


def event_mask(
    x: ArrayLike, y: ArrayLike, height: int, width: int, authors_quirk: bool = False
) -> np.ndarray:
    """Bool ``(H, W)``: which pixels saw at least one event (nearest pixel), to restrict keypoints.

    ``authors_quirk=True`` reproduces the EI-Nexus code, which builds the mask from counts scaled
    to uint8, ``(counts / counts.max() * 255).astype(uint8) > 0``: a pixel with ``c`` events drops
    out whenever ``c * 255 < counts.max()``, e.g. every single-event pixel once the busiest pixel
    has more than 255 events.
    """
    _check_shape(None, height, width)
    xa, ya, _, _ = _events(x, y, None, None)
    pix, _ = _pixel_keys(xa, ya, height, width)
    counts = np.bincount(pix, minlength=height * width).reshape(height, width)
    if not authors_quirk:
        return counts > 0
    top = counts.max()
    if top == 0:
        return np.zeros((height, width), dtype=bool)
    return (counts / top * 255).astype(np.uint8) > 0


def event_count_image(x: ArrayLike, y: ArrayLike, p: ArrayLike, height: int, width: int) -> F32:
    """Float32 ``(H, W)`` event counts (both polarities) divided by the busiest pixel's count.

    An image-like ``[0, 1]`` input for running an image model ("teacher") on events; all zeros for
    an empty window. ``p`` is only checked (length, values), not used.
    """
    _check_shape(None, height, width)
    xa, ya, _, _ = _events(x, y, None, p)
    pix, _ = _pixel_keys(xa, ya, height, width)
    counts = np.bincount(pix, minlength=height * width).astype(np.float32)
    top = counts.max()
    if top > 0:
        counts /= top
    return counts.reshape(height, width)


# --------------------------------------------------------------------------- dispatcher


def _time_surface_by_bins(
    x: ArrayLike,
    y: ArrayLike,
    t: ArrayLike,
    p: ArrayLike,
    num_bins: int,
    height: int,
    width: int,
    **kw: Any,
) -> F32:
    """``time_surface`` with the ``(num_bins, height, width)`` argument order of the others."""
    return time_surface(x, y, t, p, height, width, num_bins=num_bins, **kw)


REPRESENTATIONS: dict[str, Callable[..., F32]] = {
    "voxel": voxel_grid,
    "stack": event_stack,
    "time_surface": _time_surface_by_bins,
}


def represent(
    name: str,
    x: ArrayLike,
    y: ArrayLike,
    t: ArrayLike,
    p: ArrayLike,
    num_bins: int,
    height: int,
    width: int,
    **kw: Any,
) -> F32:
    """Build the representation called ``name`` (a config value), so callers need no if-chain."""
    fn = REPRESENTATIONS.get(name)
    if fn is None:
        raise EinexusError(
            f"unknown event representation {name!r}; expected one of {', '.join(sorted(REPRESENTATIONS))}"
        )
    return fn(x, y, t, p, num_bins, height, width, **kw)
