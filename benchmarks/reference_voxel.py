"""Straightforward reference voxel grid in the EI-Nexus / DSEC authors' style, to check and time ours against.

Torch tensors, a loop over the 8 trilinear corners, a bounds mask per corner and
``index_put_(accumulate=True)`` into a flat float32 grid, then the same non-zero mean/std
normalisation. Two deliberate deviations from the authors' code, so that it is a *correct* reference:

* corners use ``floor`` instead of ``.int()`` (truncation toward zero, which gives negative weights
  to events with coordinates in ``(-1, 0)``);
* the normalised time is computed in float64 as ``(t - t0) / (t1 - t0) * (num_bins - 1)`` (exact at
  both ends) and ``t0 == t1`` puts everything in bin 0 instead of dividing by zero.

Used by ``tests/test_events.py`` and ``benchmarks/bench_voxel_grid.py``; kept in one place.
"""

from __future__ import annotations

import numpy as np
import torch


def reference_voxel_grid(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    num_bins: int,
    height: int,
    width: int,
    normalize: bool = True,
    t_range: tuple[float, float] | None = None,
    dtype: torch.dtype = torch.float32,
) -> np.ndarray:
    """Voxel grid ``(num_bins, H, W)`` float32 by per-corner ``index_put_``; slow but obviously right.

    ``dtype`` is the accumulation type: float32 as the authors; float64 to check dense grids
    (hundreds of events a cell), where float32 accumulation itself is off by ~1e-5.
    """
    grid = torch.zeros(num_bins * height * width, dtype=dtype)
    if len(x) == 0:
        return grid.reshape(num_bins, height, width).to(torch.float32).numpy()
    xt = torch.from_numpy(np.asarray(x, dtype=np.float32))
    yt = torch.from_numpy(np.asarray(y, dtype=np.float32))
    tt = torch.from_numpy(np.asarray(t, dtype=np.float64))
    value = torch.from_numpy(np.asarray(p)).to(dtype)
    t0, t1 = (float(tt[0]), float(tt[-1])) if t_range is None else t_range
    if num_bins == 1 or t1 <= t0:
        t_norm = torch.zeros_like(tt)
    else:
        t_norm = (tt - t0) / (t1 - t0) * (num_bins - 1)
    x0 = torch.floor(xt).long()
    y0 = torch.floor(yt).long()
    b0 = torch.floor(t_norm).long()
    for xlim in (x0, x0 + 1):
        for ylim in (y0, y0 + 1):
            for tlim in (b0, b0 + 1):
                mask = (xlim < width) & (xlim >= 0) & (ylim < height) & (ylim >= 0)
                mask &= (tlim >= 0) & (tlim < num_bins)
                weights = (
                    value
                    * (1 - (xlim - xt).abs()).to(dtype)
                    * (1 - (ylim - yt).abs()).to(dtype)
                    * (1 - (tlim - t_norm).abs()).to(dtype)
                )
                index = height * width * tlim + width * ylim + xlim
                grid.index_put_((index[mask],), weights[mask], accumulate=True)
    if normalize:
        nonzero = torch.nonzero(grid, as_tuple=True)
        if nonzero[0].numel() > 0:
            mean = grid[nonzero].mean()
            std = grid[nonzero].std()
            if std > 0:
                grid[nonzero] = (grid[nonzero] - mean) / std
            else:
                grid[nonzero] = grid[nonzero] - mean
    return grid.reshape(num_bins, height, width).to(torch.float32).numpy()
