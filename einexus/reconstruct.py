"""Recurrent event-to-video reconstruction over a whole sequence, as EVREAL runs it, and its output file.

EVREAL's ``between_frames`` protocol: frame ``k`` is reconstructed from a 5-bin voxel grid of the events
``t_{k-1} <= t < t_k`` between consecutive image timestamps, the network's state carried from frame to frame
and reset (``None``) at the start of the sequence. Frame 0 has no previous timestamp; as in EVREAL, it gets
an empty voxel grid (the network still runs, so its state starts from it). EVREAL stops one frame short of
the end (its dataset has ``N - 1`` items); here every image timestamp gets a frame.

Voxel grids: ``einexus.events.voxel_grid`` without its own normalisation: linear in time between the window's
first and last event (EVREAL's ``events_to_voxel_torch`` too), and bilinear in x, y, which equals EVREAL's
nearest pixel for the integer coordinates of raw recordings (rectified coordinates are spread over their 4
pixels). Then, for methods whose ``normalize_voxels`` is set (FireNet), EVREAL's ``normalize_event_tensor``:
non-zero cells shifted by their mean and divided by their population std (``sqrt(E[v^2] - mean^2)``, at
least 1e-6); ``voxel_grid``'s own normalisation divides by the sample std, so it is not used. A window whose
events all share one timestamp puts them in bin 0 (EVREAL spreads them with a linspace).

The frames are stored by ``einexus.data.reconstructed``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from tqdm import tqdm

from einexus.data.sequence import Sequence
from einexus.errors import EinexusError
from einexus.events import voxel_grid
from einexus.models.reconstruction import Reconstructor

Events = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # x, y, t, p


def normalize_voxel(grid: np.ndarray) -> np.ndarray:
    """EVREAL's normalisation of the non-zero cells (module docstring), in place; returns ``grid``."""
    nonzero = grid != 0
    count = int(np.count_nonzero(nonzero))
    if count == 0:
        return grid
    mean = grid.sum(dtype=np.float64) / count
    std = max(float(np.sqrt(max(np.square(grid, dtype=np.float64).sum() / count - mean**2, 0.0))), 1e-6)
    np.subtract(grid, np.float32(mean), out=grid, where=nonzero)
    grid *= np.float32(1.0 / std)
    return grid


def window_voxel(events: Events, num_bins: int, height: int, width: int, normalize: bool) -> np.ndarray:
    """The ``(num_bins, H, W)`` float32 input of one window (module docstring)."""
    x, y, t, p = events
    grid = voxel_grid(x, y, t, p, num_bins, height, width, normalize=False)
    return normalize_voxel(grid) if normalize else grid


def sequence_voxels(
    events_between: Callable[[float, float], Events],
    image_t: np.ndarray,
    num_bins: int,
    height: int,
    width: int,
    normalize: bool,
) -> np.ndarray:
    """All ``N`` inputs ``(N, num_bins, H, W)`` of a sequence at once, e.g. to train on (module docstring)."""
    image_t = _checked_times(image_t)
    return np.stack(list(_voxels(events_between, image_t, num_bins, height, width, normalize)))


def array_events(
    x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray
) -> Callable[[float, float], Events]:
    """``events_between(t0, t1)`` over time-sorted arrays: the events with ``t0 <= t < t1``."""
    t = np.asarray(t, dtype=np.float64)
    if t.size and not np.all(np.diff(t) >= 0):
        raise EinexusError("event timestamps must be sorted in time")

    def between(t0: float, t1: float) -> Events:
        a, b = np.searchsorted(t, [t0, t1], side="left")
        return x[a:b], y[a:b], t[a:b], p[a:b]

    return between


def sequence_events(sequence: Sequence) -> Callable[[float, float], Events]:
    """``events_between(t0, t1)`` of an open rectified sequence."""

    def between(t0: float, t1: float) -> Events:
        w = sequence.events_between(t0, t1)
        return w.x, w.y, w.t, w.p

    return between


def _checked_times(image_t: np.ndarray) -> np.ndarray:
    image_t = np.asarray(image_t, dtype=np.float64)
    if image_t.ndim != 1 or image_t.size == 0 or not np.all(np.isfinite(image_t)):
        raise EinexusError(f"image timestamps must be a non-empty finite 1-D array, got {image_t.shape}")
    if not np.all(np.diff(image_t) >= 0):
        raise EinexusError("image timestamps must be sorted in time")
    return image_t


def _voxels(events_between, image_t, num_bins, height, width, normalize):
    """The input of every frame in turn: an empty grid for frame 0, then the events since the last frame."""
    yield np.zeros((num_bins, height, width), dtype=np.float32)
    for t0, t1 in zip(image_t[:-1], image_t[1:], strict=True):
        yield window_voxel(events_between(float(t0), float(t1)), num_bins, height, width, normalize)


def reconstruct(
    model: Reconstructor,
    events_between: Callable[[float, float], Events],
    image_t: np.ndarray,
    height: int,
    width: int,
    *,
    as_uint8: bool = False,
    progress: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """``(frames (N, H, W), image_t)``: one frame per image timestamp (module docstring).

    Frames are float32 in ``[0, 1]``, or uint8 (``round(255 * v)``, as EVREAL saves them) with ``as_uint8``.
    The model is put in eval mode and runs under ``torch.no_grad()`` on its own device.
    """
    image_t = _checked_times(image_t)
    model.eval()
    device = next(model.parameters()).device
    frames = np.empty((len(image_t), height, width), dtype=np.float32)
    voxels = _voxels(events_between, image_t, model.num_bins, height, width, model.normalize_voxels)
    state = None
    with torch.no_grad():
        for k, grid in enumerate(
            tqdm(voxels, total=len(image_t), desc=model.display_name, unit="frame", disable=not progress)
        ):
            image, state = model(torch.from_numpy(grid)[None].to(device), state)
            frames[k] = image[0, 0].cpu().numpy()
    return (to_uint8(frames) if as_uint8 else frames), image_t


def reconstruct_sequence(
    model: Reconstructor, sequence: Sequence, *, as_uint8: bool = False, progress: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """``reconstruct`` at the frame timestamps of an open rectified sequence."""
    return reconstruct(
        model,
        sequence_events(sequence),
        sequence.image_t,
        sequence.height,
        sequence.width,
        as_uint8=as_uint8,
        progress=progress,
    )


def to_uint8(frames: np.ndarray) -> np.ndarray:
    """``[0, 1]`` floats to 8-bit grey (``round(255 * v)``, clipped)."""
    return np.clip(np.round(np.asarray(frames, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)
