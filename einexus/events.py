"""Event representations: turn a window of events into dense tensors a network can take.

Every function is vectorised numpy: no Python loop over events, so a 1M-event window costs
tens of milliseconds rather than seconds.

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

    # Scatter in blocks of consecutive events: a block's scratch arrays stay in cache, and for
    # time-sorted input its corners hit only one or two time slabs of the accumulator. The grid
    # is padded by one cell on every side (one slab before and after in time), so corners at -1 or
    # at W/H/num_bins land in padding instead of needing eight bounds masks; it is cropped below.
    hp, wp = height + 2, width + 2
    slab = hp * wp
    acc = np.zeros((num_bins + 2) * slab, dtype=np.float64)
    ws = _Splatter(min(xa.size, _BLOCK), wp, slab, upper=num_bins > 1)
    for start in range(0, xa.size, _BLOCK):
        s = slice(start, start + _BLOCK)
        ws.splat(acc, xa[s], ya[s], tn[s], pa[s])
    grid[...] = acc.reshape(num_bins + 2, hp, wp)[1:-1, 1:-1, 1:-1]

    if normalize:
        _normalize_nonzero(grid)
    return grid


def _in_range(v: np.ndarray, hi: int) -> np.ndarray | None:
    """Mask of ``-1 <= v < hi`` (a corner can still land on the grid), or None if all are in."""
    if v.min() >= -1 and v.max() < hi:
        return None
    return (v >= -1) & (v < hi)


# Events per block: big enough that per-call overhead is small, small enough that the scratch
# arrays (84 bytes an event, ~5 MB) stay in cache and a huge window needs no huge temporaries.
# 2**12 .. 2**18 all measured within noise of each other on 1M events.
_BLOCK = 1 << 16


class _Splatter:
    """Scratch buffers reused by every block of one voxel grid, and the scatter itself.

    Reuse matters: fresh multi-MB temporaries are returned to and refetched from the OS each time
    (page faults), which costs more than the arithmetic. The scatter is ``np.add.at``, which since
    numpy 1.25 has a fast path for a 1-D intp index and matching float64 dtypes: on a 346x260 slab
    it measured ~1.5x faster than ``bincount`` plus adding its slab-sized result, and far faster for
    small windows (no slab-sized temporary per call). It is exact for repeated indices.
    """

    def __init__(self, cap: int, wp: int, slab: int, upper: bool):
        self.wp, self.slab, self.upper = wp, slab, upper
        self.fl = np.empty(cap, dtype=np.float32)
        self.fx = np.empty(cap, dtype=np.float64)
        self.fy = np.empty(cap, dtype=np.float64)
        self.lin = np.empty(cap, dtype=np.float64)
        self.base = np.empty(cap, dtype=np.intp)
        self.wt = np.empty((2, cap), dtype=np.float64)
        self.wy = np.empty((2, cap), dtype=np.float64)
        self.wx = np.empty((2, cap), dtype=np.float64)

    def splat(self, acc: np.ndarray, x: np.ndarray, y: np.ndarray, tn: np.ndarray, p: np.ndarray) -> None:
        """Add the 8 trilinear corners of these events (``tn`` in bin units) into padded ``acc``."""
        n = x.size
        wp, slab = self.wp, self.slab
        fl, fx, fy, lin, base = self.fl[:n], self.fx[:n], self.fy[:n], self.lin[:n], self.base[:n]
        w_lo, w_hi = self.wt[0, :n], self.wt[1, :n]

        # Flat index of the padded lower corner (b0+1, y0+1, x0+1), formed in float64 (exact).
        np.floor(tn, out=w_hi)
        np.subtract(tn, w_hi, out=w_lo)  # ft in [0, 1), kept in w_lo for a moment
        np.multiply(w_hi, float(slab), out=lin)
        np.floor(y, out=fl)
        np.subtract(y, fl, out=fy)  # exact in float32, then widened
        np.multiply(fl, float(wp), out=w_hi, dtype=np.float64)
        np.add(lin, w_hi, out=lin)
        np.floor(x, out=fl)
        np.subtract(x, fl, out=fx)
        np.add(lin, fl, out=lin, dtype=np.float64)
        np.add(lin, slab + wp + 1, out=base, casting="unsafe")

        # Time weights in float64, so that 1 - ft neither rounds a tiny weight to 0 nor the reverse.
        np.multiply(w_lo, p, out=w_hi)  # p * ft
        np.copyto(w_lo, p)
        np.subtract(w_lo, w_hi, out=w_lo)  # p * (1 - ft)
        wy_lo, wy_hi = self.wy[0, :n], self.wy[1, :n]
        wx_lo, wx_hi = self.wx[0, :n], self.wx[1, :n]
        for t_off, wt in ((0, w_lo), (slab, w_hi)) if self.upper else ((0, w_lo),):
            np.multiply(wt, fy, out=wy_hi)
            np.subtract(wt, wy_hi, out=wy_lo)
            for y_off, wy in ((0, wy_lo), (wp, wy_hi)):
                np.multiply(wy, fx, out=wx_hi)
                np.subtract(wy, wx_hi, out=wx_lo)
                off = t_off + y_off
                np.add.at(acc[off:], base, wx_lo)
                np.add.at(acc[off + 1 :], base, wx_hi)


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
