"""Event representations: turn a window of events into dense tensors a network can take.

Every function is vectorised numpy, or (the voxel grid) compiled numba passes: no Python loop over
events, so a 1M-event window costs milliseconds, not seconds.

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
    (sorted input, the normal case, is faster: see ``_splat_trilinear``).

    With ``normalize``, the non-zero cells are shifted to mean 0 and scaled to std 1 (unbiased
    std, as ``torch.std`` in the authors' code); empty cells stay 0. If the std is 0 or undefined
    (one non-zero cell) only the mean is subtracted, so the result is always finite.
    """
    _check_shape(num_bins, height, width)
    xa, ya, ta, pa = _events(x, y, t, p)
    assert ta is not None and pa is not None
    if xa.size == 0:
        return np.zeros((num_bins, height, width), dtype=np.float32)

    t0, t1 = _window(ta, t_range)
    timed = not (num_bins == 1 or t1 <= t0)  # written so that a NaN window drops the events
    grid = np.empty((num_bins, height, width), dtype=np.float32)  # every cell is written by _emit_slabs
    ring = np.zeros((2, height + 2, width + 2), dtype=np.float64)  # enough for time-sorted input
    done, stats = _splat_trilinear(grid, ring, xa, ya, ta, pa, t0, t1 - t0, timed)
    if not done:  # out of time order: start again with a slot for each of the num_bins + 2 slabs
        ring = np.zeros((1 << (num_bins + 1).bit_length(), height + 2, width + 2), dtype=np.float64)
        done, stats = _splat_trilinear(grid, ring, xa, ya, ta, pa, t0, t1 - t0, timed)
    if normalize:
        _normalize_nonzero(grid, stats)
    return grid


_BLOCK = 256  # events per block in _splat_trilinear: their corners (8 weights, 3 indices: 22 kB) stay in L1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _splat_trilinear(
    grid: np.ndarray,
    ring: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    t0: float,
    span: float,
    timed: bool,
) -> tuple[bool, np.ndarray]:  # pragma: no cover - compiled; covered through voxel_grid
    """Add each event's 8 trilinear corners, in float64, then write ``grid``; False if ``ring`` is too short.

    Accumulation is float64 (many small weights on one cell lose ~1e-5 in float32), but a float64 grid of
    346x260x16 is 12 MB, far more than a core's 2 MB L2 cache, and fetching it bounded the scattered adds.
    So the sums go into ``ring``: ``slots`` padded slabs of ``(H + 2, W + 2)`` cells, slab ``s`` (bin
    ``s - 1``; slabs 0 and ``num_bins + 1`` and the border are padding that catches the dropped corners
    without bounds checks) in slot ``s % slots`` (``slots`` is a power of two, so that this is a bit mask,
    not a division on every corner). A time-sorted stream only ever needs two slabs (1.5 MB); when it
    moves on, the finished slab goes to ``grid`` as float32 (``_emit_slabs``). An event earlier than the
    slabs still held returns False with ``grid`` incomplete, and the caller starts again with a slot for
    every slab.

    Events go in blocks: a branch-free pass that numba vectorises works out every corner's index and
    weight (a dropped event, with no corner on the grid or NaN, gets weight 0 and slab -1), then a scalar
    pass adds them: about a quarter faster than one loop that does both. The ring moves on once per
    block, before its adds, unless the block's slabs do not fit in it at once (in sorted input, the one
    block per bin that straddles two bins); then it moves event by event. Indices are unsigned so that
    numba emits no negative-index wrap-around on the 8 writes. Also returns the count, sum and sum of
    squares of the non-zero cells of ``grid``, for the normalisation.
    """
    num_bins, height, width = grid.shape
    slots = ring.shape[0]
    wp = np.uint64(width + 2)
    slab = np.uint64((height + 2) * (width + 2))
    slot_mask = np.uint64(slots - 1)
    one = np.uint64(1)
    acc = ring.reshape(-1)
    stats = np.zeros(3)
    lower = np.empty(_BLOCK, dtype=np.int64)  # slab of the bin at or below each event, -1: dropped
    offset = np.empty((2, _BLOCK), dtype=np.uint64)  # flat index of the (x0, y0) corner in both slabs
    weight = np.empty((8, _BLOCK))  # per slab: (x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)
    base = 0  # the ring holds slabs base .. base + slots - 1
    for start in range(0, x.shape[0], _BLOCK):
        xb = x[start : start + _BLOCK]
        yb = y[start : start + _BLOCK]
        tb = t[start : start + _BLOCK]
        pb = p[start : start + _BLOCK]
        n = xb.shape[0]
        first = num_bins + 2  # lowest and highest slab_lo of the kept events in the block
        last = -1
        for j in range(n):
            xv = xb[j]
            yv = yb[j]
            # this order maps t0 -> 0 and t1 -> num_bins - 1 exactly: no stray 1e-16 weights
            tn = (tb[j] - t0) / span * (num_bins - 1) if timed else 0.0
            kept = xv >= -1 and xv < width and yv >= -1 and yv < height and tn >= -1 and tn < num_bins
            xv = xv if kept else np.float32(0)  # a safe stand-in, so that NaN never reaches an int
            yv = yv if kept else np.float32(0)
            tn = tn if kept else 0.0
            xf = np.floor(xv)
            yf = np.floor(yv)
            tf = np.floor(tn)
            fx = np.float64(xv - xf)  # exact in float32, then widened
            fy = np.float64(yv - yf)
            slab_lo = np.int64(tf) + 1
            lower[j] = slab_lo if kept else -1
            first = min(first, slab_lo if kept else num_bins + 2)
            last = max(last, slab_lo if kept else -1)
            pixel = np.uint64(yf + 1) * wp + np.uint64(xf + 1)
            pv = np.float64(pb[j]) if kept else 0.0  # a dropped event adds +0.0 somewhere: no change
            w_hi = pv * (tn - tf)
            for step in range(2):
                offset[step, j] = (np.uint64(slab_lo + step) & slot_mask) * slab + pixel
                wt = w_hi if step else pv - w_hi  # p * ft, p * (1 - ft)
                wy_hi = wt * fy
                wy_lo = wt - wy_hi
                wx_hi = wy_lo * fx
                weight[4 * step, j] = wy_lo - wx_hi
                weight[4 * step + 1, j] = wx_hi
                wx_hi = wy_hi * fx
                weight[4 * step + 2, j] = wy_hi - wx_hi
                weight[4 * step + 3, j] = wx_hi
        held = first >= base and last - first <= slots - 2  # the ring can hold the whole block's slabs
        if held and last + 2 > base + slots:
            _emit_slabs(grid, ring, base, last + 2 - slots, stats)
            base = last + 2 - slots
        for j in range(n):
            if not held:  # the block crosses slabs: move the ring on event by event
                slab_lo = lower[j]
                if slab_lo < 0:
                    continue
                if slab_lo < base:
                    return False, stats
                if slab_lo + 2 > base + slots:
                    _emit_slabs(grid, ring, base, slab_lo + 2 - slots, stats)
                    base = slab_lo + 2 - slots
            for step in range(2):
                off = offset[step, j]
                acc[off] += weight[4 * step, j]
                acc[off + one] += weight[4 * step + 1, j]
                acc[off + wp] += weight[4 * step + 2, j]
                acc[off + wp + one] += weight[4 * step + 3, j]
    _emit_slabs(grid, ring, base, num_bins + 2, stats)
    return True, stats


@numba.njit(cache=True, nogil=True, fastmath={"reassoc"})
def _emit_slabs(
    grid: np.ndarray, ring: np.ndarray, start: int, stop: int, stats: np.ndarray
) -> None:  # pragma: no cover - compiled; covered through voxel_grid
    """Move slabs ``start .. stop - 1`` from ``ring`` to ``grid`` (unpadded float32) and zero their slots.

    Adds each slab's non-zero count, sum and sum of squares to ``stats`` while it is in cache, so that the
    normalisation needs no pass of its own to find them (``reassoc`` lets these float64 sums vectorise).
    A slab past ``start + slots`` was never held; its slot has just been zeroed, so it comes out empty.
    """
    num_bins, height, width = grid.shape
    slot_mask = ring.shape[0] - 1
    for s in range(start, stop):
        slab = ring[s & slot_mask]
        if 1 <= s <= num_bins:
            out = grid[s - 1]
            count = 0
            total = 0.0
            total_sq = 0.0
            for r in range(height):
                for c in range(width):
                    v = np.float32(slab[r + 1, c + 1])
                    out[r, c] = v
                    count += v != 0
                    total += v
                    total_sq += np.float64(v) * v
            stats[0] += count
            stats[1] += total
            stats[2] += total_sq
        slab[...] = 0.0


@numba.njit(cache=True, nogil=True)
def _normalize_nonzero(grid: np.ndarray, stats: np.ndarray) -> None:  # pragma: no cover - compiled
    """In place: mean/std-normalise only the non-zero cells, as the EI-Nexus code does; one pass.

    ``stats`` (count, sum, sum of squares, float64, from ``_emit_slabs``) give the variance as
    ``(sum_sq - sum * mean) / (count - 1)``; in float64 this loses only ~1e-16 * mean^2 / var, far below
    float32 resolution unless the non-zero cells all but agree (then the result is ~0 either way).
    """
    count, total, total_sq = stats[0], stats[1], stats[2]
    if count == 0:
        return
    mean = total / count
    scale = 1.0
    if count > 1:
        var = (total_sq - total * mean) / (count - 1)
        if var > 0 and np.isfinite(var):
            scale = 1.0 / np.sqrt(var)
    cells = grid.reshape(-1)
    for i in range(cells.shape[0]):
        v = cells[i]
        cells[i] = np.float32((v - mean) * scale) if v != 0 else v  # empty cells stay exactly +0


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
