"""Self-supervised training of the SuperPoint and SiLK image extractors on homography-related views.

No official SuperPoint or SiLK weights are available offline, so the workflow trains its own with a
SiLK-style objective (Gleize et al., ICCV 2023) that needs no labels, only pairs of views of a photograph
or frame related by a known random homography (``homographies.sample_view_pair``):

(a) **Descriptor loss**: the anchors are view 0's descriptor locations (pixels for SiLK, whose descriptors
    are full resolution; cell centres ``8c + 4`` for SuperPoint, whose descriptors are at 1/8) whose warped
    position lies inside view 1; an anchor's partner is view 1's descriptor at that exact position, read
    the way a keypoint's descriptor is read at evaluation (bilinear between cells). The cosine similarities
    of all anchors with all partners, divided by ``temperature``, give a row softmax (0 -> 1) and a column
    softmax (1 -> 0), the two factors of the dual softmax; the loss is their cross-entropy at the true
    pairs. Partners at exact positions make the objective reachable (nearest-cell rounding would leave
    SuperPoint up to half a cell off) and the negatives are the other anchors' partners, the same kind of
    points a keypoint must be told apart from at evaluation.

(b) **Keypoint loss on matchability**: the detector is taught where a keypoint would be matched correctly.
    Targets come from detached descriptors and the views; only locations whose correspondence lies inside
    the other view count (whether a point leaves the view is not a property of the image the detector could
    learn).

    - SiLK (one logit per pixel), as in SiLK: a pixel is matchable when its descriptor and that of a pixel
      within ``match_tolerance_px`` of its true correspondence are mutual nearest neighbours among all
      pixels of both views; BCE of ``sigmoid(logit)`` against it.
    - SuperPoint (65-way softmax per 8x8 cell, 64 pixels + dustbin): the target of a cell is one-hot on its
      best-localised matchable pixel that is a local maximum of the ``localisation_margin`` (largest margin
      among the peaks of ``PEAK_WINDOW x PEAK_WINDOW`` windows), all mass on the dustbin when it has none,
      and the loss is the cross-entropy of the softmax against it, over cells whose 64 pixels all have a
      correspondence. One-hot, as SuperPoint's own labels are, because about a quarter of all pixels are
      matchable: a target uniform over them is nearly flat, and a detector trained on it ranked pixels by
      their position in the cell, not by content (tried: 24% of all keypoints on one of the 64 cell
      positions, Repeatability@1 0.25 between unrelated frames). Peaks only, because the plain maximum of a
      cell lands on its border wherever the margin keeps rising into the next cell: the four corner pixels
      were then twice as often the target as the others and the detector learnt them (tried: 47% of all
      keypoints on one corner). Among peaks, the target's position in the cell is uniform to within
      sampling noise. A pixel is matchable
      when (i) its cell is descriptor-matchable: the cell's descriptor and its partner (as in (a)) are
      mutual nearest neighbours among all anchors and partners, which is what matching sparse keypoints by
      their interpolated descriptors needs, and (ii) it is *localisable*: the neighbourhood correlates with
      the other view, resampled through ``H``, better at the true position than at any position farther than
      ``match_tolerance_px`` along the 8 compass directions (``localisation_margin`` > 0). Why both:
      SuperPoint's descriptors are sampled every 8 px and interpolated in between, so they tell cells
      apart but cannot say which pixel of a cell will be found again; a dense pixel-level descriptor
      criterion (SiLK's) then
      marks pixels by their position in the cell grid, not by content, and the detector learns nothing
      repeatable (tried: detections were no more repeatable than a random network's). (ii) is the
      content-based part, true at corners and blobs and false on edges, flat areas and periodic texture,
      measured on the very pair of views; the cross-entropy puts a cell's mass where a keypoint would be
      both told apart and found again, and on the dustbin where none would, which is what the 65-way head
      encodes.

Optimisation: AdamW, linear warm-up then cosine decay to zero, batches drawn from a seeded
``np.random.Generator``, a checkpoint every ``checkpoint_every`` steps and at the end
(``checkpointing.save_checkpoint``), so an interrupted run resumes bit-identically. The checkpoint's config
holds the training config, the seed, the image pool's fingerprint, the device and the thread count, so a
checkpoint of anything else is set aside and training starts afresh (``checkpointing.resume_or_start``).
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from tqdm import tqdm

from einexus.data.homographies import (
    HomographyRanges,
    PhotometricNoise,
    photometric_noise,
    sample_view_pair,
)
from einexus.errors import EinexusError
from einexus.models.checkpoints import ImageExtractor
from einexus.models.keypoints import sample_descriptors
from einexus.models.registry import new_image_extractor
from einexus.names import TRAINABLE_EXTRACTORS
from einexus.train.checkpointing import deterministic_algorithms, resume_or_start, save_checkpoint

SIMILARITY_CHUNK = 1 << 22  # entries of one block of the dense similarity matrix (16 MiB in float32)
PATCH = 5  # side of the neighbourhoods ``localisation_margin`` correlates
LOCAL_RADIUS = 4  # largest shift ``localisation_margin`` tries: half a SuperPoint cell
PEAK_WINDOW = 5  # a SuperPoint keypoint target is a maximum of the localisation margin in such a window

StepCallback = Callable[[int, dict[str, float]], None]


@dataclass(frozen=True)
class TrainingConfig:
    """The resolved training parameters of one architecture (``resolve_training_config``)."""

    steps: int
    batch: int
    crop: int
    lr: float
    weight_decay: float
    warmup_steps: int
    temperature: float
    keypoint_weight: float
    match_tolerance_px: float
    frame_probability: float
    checkpoint_every: int
    log_every: int
    homography: HomographyRanges
    photometric: PhotometricNoise

    @classmethod
    def from_dict(cls, cfg: Mapping) -> TrainingConfig:
        """From ``resolve_training_config``'s flat dict."""
        return cls(
            steps=int(cfg["steps"]),
            batch=int(cfg["batch"]),
            crop=int(cfg["crop"]),
            lr=float(cfg["lr"]),
            weight_decay=float(cfg["weight_decay"]),
            warmup_steps=int(cfg["warmup_steps"]),
            temperature=float(cfg["temperature"]),
            keypoint_weight=float(cfg["keypoint_weight"]),
            match_tolerance_px=float(cfg["match_tolerance_px"]),
            frame_probability=float(cfg["frame_probability"]),
            checkpoint_every=int(cfg["checkpoint_every"]),
            log_every=int(cfg["log_every"]),
            homography=HomographyRanges.from_config(cfg["homography"]),
            photometric=PhotometricNoise.from_config(cfg["photometric"]),
        )


def resolve_training_config(training: Mapping, extractor: str) -> dict:
    """The flat training config of ``extractor``: shared keys, then the architecture's own overrides."""
    if extractor not in TRAINABLE_EXTRACTORS:
        raise EinexusError(
            f"no self-supervised training for {extractor!r}; trainable: {', '.join(TRAINABLE_EXTRACTORS)}"
        )
    shared = {key: value for key, value in training.items() if key not in TRAINABLE_EXTRACTORS}
    return {**shared, **training[extractor]}


# --- training images ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainingImages:
    """The grey uint8 images views are cut from: photographs and sequence frames.

    ``draw`` picks a frame with probability ``frame_probability`` (when there are frames and photographs),
    else a photograph, uniformly within the chosen kind.
    """

    photos: Sequence[np.ndarray]
    frames: Sequence[np.ndarray]

    def __post_init__(self) -> None:
        if not self.photos and not self.frames:
            raise EinexusError("no training images: give photographs or sequence frames")

    def draw(self, rng: np.random.Generator, frame_probability: float) -> np.ndarray:
        use_frames = not self.photos or (bool(self.frames) and rng.uniform() < frame_probability)
        kind = self.frames if use_frames else self.photos
        return kind[int(rng.integers(len(kind)))]

    def fingerprint(self) -> str:
        """A short hash of every pixel, so that a checkpoint trained on other images is never resumed."""
        digest = hashlib.sha256()
        for kind in (self.photos, self.frames):
            digest.update(str(len(kind)).encode())
            for image in kind:
                digest.update(str(image.shape).encode())
                digest.update(np.ascontiguousarray(image).tobytes())
        return digest.hexdigest()[:16]


def draw_batch(
    images: TrainingImages, rng: np.random.Generator, config: TrainingConfig
) -> tuple[Tensor, Tensor, Tensor]:
    """``(views0, views1, H)``: ``[B, 1, crop, crop]`` float32 views, ``[B, 3, 3]`` float64 ``H`` (0 -> 1)."""
    views0, views1, homographies = [], [], []
    for _ in range(config.batch):
        image = images.draw(rng, config.frame_probability)
        pair = sample_view_pair(image, config.crop, config.crop, config.homography, rng)
        views0.append(photometric_noise(pair.view0, rng, config.photometric))
        views1.append(photometric_noise(pair.view1, rng, config.photometric))
        homographies.append(pair.H)
    as_tensor = lambda views: torch.from_numpy(np.stack(views))[:, None]  # noqa: E731
    return as_tensor(views0), as_tensor(views1), torch.from_numpy(np.stack(homographies))


# --- ground-truth correspondences ---------------------------------------------------------------------------


def location_centres(height: int, width: int, stride: int, device: torch.device) -> Tensor:
    """``[h*w, 2]`` (x, y) centres of the ``stride``-cells of an ``height x width`` view, row-major."""
    rows = torch.arange(height // stride, device=device, dtype=torch.float64) * stride + stride / 2
    cols = torch.arange(width // stride, device=device, dtype=torch.float64) * stride + stride / 2
    grid_y, grid_x = torch.meshgrid(rows, cols, indexing="ij")
    return torch.stack([grid_x.reshape(-1), grid_y.reshape(-1)], dim=-1)


def warp_points(points: Tensor, H: Tensor) -> Tensor:
    """``[N, 2]`` points through ``[B, 3, 3]`` homographies: ``[B, N, 2]`` (float64)."""
    homogeneous = torch.cat([points, torch.ones_like(points[:, :1])], dim=1)
    mapped = torch.einsum("bij,nj->bni", H.to(points), homogeneous)
    return mapped[..., :2] / mapped[..., 2:]


def nearest_location(points: Tensor, height: int, width: int, stride: int) -> Tensor:
    """Row-major index of the ``stride``-cell holding each point of ``[B, N, 2]``; ``-1`` outside the view."""
    col = torch.floor(points[..., 0] / stride)
    row = torch.floor(points[..., 1] / stride)
    w, h = width // stride, height // stride
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    index = (row * w + col).long()
    return torch.where(inside, index, torch.full_like(index, -1))


# --- descriptor loss ----------------------------------------------------------------------------------------


def _flat(descriptors: Tensor) -> Tensor:
    """``[B, D, h, w]`` -> ``[B, h*w, D]`` (row-major locations, as ``location_centres``)."""
    return descriptors.flatten(2).transpose(1, 2)


def anchors_and_partners(src: Tensor, dst: Tensor, H: Tensor, stride: int) -> tuple[Tensor, Tensor, Tensor]:
    """``(anchors [B, N, D], partners [B, N, D], inside [B, N])`` for ``src``'s locations (docstring, (a)).

    Anchor ``i`` is ``src``'s descriptor at location ``i``; its partner is ``dst``'s descriptor at the warped
    position, read as ``keypoints.sample_descriptors`` reads a keypoint's (bilinear between cells, the pixel
    itself at stride 1); ``inside``: that position lies in ``dst``'s view.
    """
    _, _, h, w = src.shape
    centres = location_centres(h * stride, w * stride, stride, src.device)
    warped = warp_points(centres, H)  # [B, N, 2]
    inside = nearest_location(warped, h * stride, w * stride, stride) >= 0
    warped = torch.where(inside[..., None], warped, torch.zeros_like(warped)).to(dst.dtype)
    return _flat(src), sample_descriptors(dst, warped, stride), inside


def descriptor_loss(desc0: Tensor, desc1: Tensor, H: Tensor, stride: int, temperature: float) -> Tensor:
    """Dual-softmax cross-entropy at the ground-truth correspondences (module docstring, (a)).

    ``desc0``/``desc1``: ``[B, D, h, w]`` unit descriptors at ``stride``; ``H`` ``[B, 3, 3]`` maps 0 -> 1.
    Anchor ``i`` (``anchors_and_partners``) must pick partner ``i`` among all partners (row softmax,
    0 -> 1) and partner ``i`` anchor ``i`` among all anchors (column softmax, 1 -> 0); the loss is the mean
    of both cross-entropies over all anchors of the batch (0 when no anchor has a partner).
    """
    anchors, partners, inside = anchors_and_partners(desc0, desc1, H, stride)
    anchors = anchors / temperature
    total, count = desc0.new_zeros(()), 0
    for b in range(desc0.shape[0]):
        index = torch.nonzero(inside[b])[:, 0]
        logits = anchors[b, index] @ partners[b, index].T
        target = torch.arange(len(index), device=desc0.device)
        total = total + F.cross_entropy(logits, target, reduction="sum")
        total = total + F.cross_entropy(logits.T, target, reduction="sum")
        count += len(index)
    return total / (2 * max(count, 1))


# --- matchability -------------------------------------------------------------------------------------------


def candidate_pixels(points: Tensor, height: int, width: int, tolerance: float) -> tuple[Tensor, Tensor]:
    """``(index, ok)`` ``[N, K]``: the pixels whose centres lie within ``tolerance`` px of each point.

    ``index`` is row-major (0 where not ``ok``); ``ok`` marks real candidates inside the view.
    """
    reach = math.ceil(tolerance)
    steps = torch.arange(-reach, reach + 1, device=points.device, dtype=points.dtype)
    offsets = torch.stack(torch.meshgrid(steps, steps, indexing="xy"), dim=-1).reshape(1, -1, 2)
    pixels = torch.floor(points)[:, None, :] + offsets  # [N, K, 2] (col, row)
    distance = (pixels + 0.5 - points[:, None, :]).norm(dim=-1)
    inside = (
        (pixels[..., 0] >= 0) & (pixels[..., 0] < width) & (pixels[..., 1] >= 0) & (pixels[..., 1] < height)
    )
    ok = inside & (distance <= tolerance)
    index = (pixels[..., 1] * width + pixels[..., 0]).long()
    return torch.where(ok, index, torch.zeros_like(index)), ok


def mutual_hits(x: Tensor, y: Tensor, index: Tensor, ok: Tensor) -> Tensor:
    """``[N, K]``: candidate ``index[i, k]`` is row ``i``'s unique maximum of ``x @ y.T`` and ``i`` attains
    that column's maximum, i.e. the pair is a mutual nearest neighbour.

    Works by blocks of rows, so the ``[N, M]`` similarity never exists whole, and with maxima rather than
    argmaxes (several times faster on CPU): candidates are compared with the very values their block
    holds, so equality is exact. A row whose maximum is tied (identical descriptors, e.g. a saturated
    region) has no hit: such a pixel cannot be matched reliably.
    """
    n, m = x.shape[0], y.shape[0]
    chunk = max(1, SIMILARITY_CHUNK // max(m, 1))
    column_max = torch.full((m,), float("-inf"), dtype=x.dtype, device=x.device)
    values = torch.empty(index.shape, dtype=x.dtype, device=x.device)
    at_row_max = torch.zeros_like(ok)
    for start in range(0, n, chunk):
        rows = slice(start, start + chunk)
        block = x[rows] @ y.T
        row_max = block.amax(dim=1, keepdim=True)
        values[rows] = block.gather(1, index[rows])
        hit = ok[rows] & (values[rows] == row_max)
        candidates = torch.nonzero(hit.any(dim=1))[:, 0]
        unique = (block[candidates] == row_max[candidates]).sum(dim=1) == 1
        hit[candidates] &= unique[:, None]
        at_row_max[rows] = hit
        column_max = torch.maximum(column_max, block.amax(dim=0))
    return at_row_max & (values == column_max[index])


def valid_pixels(H: Tensor, height: int, width: int) -> Tensor:
    """``[B, H*W]``: the pixel's correspondence under ``H`` lies inside the other view."""
    centres = location_centres(height, width, 1, H.device)
    return nearest_location(warp_points(centres, H), height, width, 1) >= 0


def silk_matchable(desc0: Tensor, desc1: Tensor, H: Tensor, tolerance: float) -> tuple[Tensor, Tensor]:
    """SiLK's per-pixel matchability of both views, ``(positive0, positive1)``, bool ``[B, H*W]``.

    A pixel is positive when it has a correspondence in the other view and its descriptor and that of a
    pixel within ``tolerance`` px of the correspondence are mutual nearest neighbours among all pixels of
    both views. No gradient flows through it.
    """
    with torch.no_grad():
        batch, _, height, width = desc0.shape
        centres = location_centres(height, width, 1, desc0.device)
        to1 = warp_points(centres, H)
        valid0 = valid_pixels(H, height, width)
        positive0, positive1 = torch.zeros_like(valid0), torch.zeros_like(valid0)
        cells0, cells1 = _flat(desc0.float()), _flat(desc1.float())
        for b in range(batch):
            index, ok = candidate_pixels(to1[b], height, width, tolerance)
            hits = mutual_hits(cells0[b], cells1[b], index, ok & valid0[b, :, None])
            positive0[b] = hits.any(dim=1)
            positive1[b, index[hits]] = True
    return positive0, positive1


def cell_matchable(src: Tensor, dst: Tensor, H: Tensor, stride: int) -> Tensor:
    """``[B, h*w]``: a cell of ``src`` whose descriptor and its partner in ``dst`` (``anchors_and_partners``)
    are mutual nearest neighbours among all anchors and partners, as keypoints spread over the views are."""
    with torch.no_grad():
        anchors, partners, inside = anchors_and_partners(src, dst, H, stride)
        sims = (anchors @ partners.transpose(1, 2)).masked_fill(
            ~(inside[:, :, None] & inside[:, None, :]), -2.0
        )
        diagonal = torch.arange(sims.shape[1], device=src.device)
        return inside & (sims.argmax(dim=2) == diagonal) & (sims.argmax(dim=1) == diagonal)


def _box_sum(x: Tensor) -> Tensor:
    """Sum over each pixel's ``PATCH x PATCH`` neighbourhood (zeros outside), from a float64 integral image:
    several times faster on CPU than pooling or convolving, and exact enough for products of small values."""
    height, width = x.shape[-2:]
    half = PATCH // 2
    integral = F.pad(x.double(), (half + 1, half, half + 1, half)).cumsum(-1).cumsum(-2)
    rows, cols = slice(PATCH, PATCH + height), slice(PATCH, PATCH + width)
    box = integral[..., rows, cols] - integral[..., :height, cols] - integral[..., rows, :width]
    return (box + integral[..., :height, :width]).to(x.dtype)


def _local_mean(x: Tensor) -> Tensor:
    """Mean over each pixel's ``PATCH x PATCH`` neighbourhood inside the image."""
    return _box_sum(x) / _box_sum(torch.ones_like(x[:1, :1]))


def localisation_margin(view: Tensor, other: Tensor, H: Tensor, tolerance: float) -> Tensor:
    """``[B, H*W]``: how much better each pixel of ``view`` correlates with ``other`` at its true position
    than anywhere more than ``tolerance`` px away; positive = the pixel is pinned down to ``tolerance`` px.

    ``other`` (the other view, ``H``: view -> other) is resampled into ``view``'s frame; at each pixel the
    normalised cross-correlation of the ``PATCH x PATCH`` neighbourhoods is computed for no shift and for
    shifts along the 8 compass directions by more than ``tolerance`` and up to ``LOCAL_RADIUS`` px. The
    margin is the NCC at no shift minus the best shifted one: positive at corners and blobs; not on edges
    (shifts along the edge tie), nor in flat or noise-only areas, nor in periodic texture.
    """
    with torch.no_grad():
        batch, _, height, width = view.shape
        centres = location_centres(height, width, 1, view.device)
        scale = torch.tensor([width, height], dtype=centres.dtype, device=view.device)
        grid = (2.0 * warp_points(centres, H) / scale - 1.0).reshape(batch, height, width, 2).to(other.dtype)
        aligned = F.grid_sample(other, grid, mode="bilinear", padding_mode="border", align_corners=False)
        mean0 = _local_mean(view)
        centred0 = view - mean0
        var0 = _local_mean(centred0 * centred0)
        r = LOCAL_RADIUS
        padded = F.pad(aligned, (r, r, r, r), mode="replicate")
        compass = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
        far = range(math.floor(tolerance) + 1, r + 1)
        shifts = [(0, 0)] + [(d * ux, d * uy) for d in far for ux, uy in compass]
        shifted = torch.cat(
            [padded[..., r + dy : r + dy + height, r + dx : r + dx + width] for dx, dy in shifts], 1
        )
        centred1 = shifted - _local_mean(shifted)
        ncc = _local_mean(centred0 * centred1) / torch.sqrt(var0 * _local_mean(centred1 * centred1) + 1e-8)
        return (ncc[:, 0] - ncc[:, 1:].amax(dim=1)).flatten(1)


def superpoint_matchable(
    views0: Tensor, views1: Tensor, desc0: Tensor, desc1: Tensor, H: Tensor, stride: int, tolerance: float
) -> tuple[Tensor, Tensor]:
    """SuperPoint's per-pixel matchability of both views, ``(margin0, margin1)``, float ``[B, H*W]``: the
    ``localisation_margin`` where the pixel has a correspondence and lies in a ``cell_matchable`` cell, and
    ``-inf`` elsewhere; a pixel is matchable where its margin is positive (docstring, (b))."""
    out = []
    for view, other, desc, desc_other, to_other in (
        (views0, views1, desc0, desc1, H),
        (views1, views0, desc1, desc0, torch.linalg.inv(H)),
    ):
        batch, _, height, width = view.shape
        cells = cell_matchable(desc, desc_other, to_other, stride).float()
        cells = cells.reshape(batch, 1, height // stride, width // stride)
        in_cell = F.interpolate(cells, scale_factor=stride, mode="nearest").flatten(1) > 0
        keep = in_cell & valid_pixels(to_other, height, width)
        margin = localisation_margin(view, other, to_other, tolerance)
        out.append(margin.masked_fill(~keep, float("-inf")))
    return out[0], out[1]


# --- keypoint losses ----------------------------------------------------------------------------------------


def silk_keypoint_loss(logits: Tensor, positive: Tensor, valid: Tensor) -> Tensor:
    """BCE of one logit per pixel (``[B, 1, H, W]``) against matchability, over valid pixels."""
    flat = logits.flatten(1)
    loss = F.binary_cross_entropy_with_logits(flat, positive.to(flat.dtype), reduction="none")
    return (loss * valid).sum() / valid.sum().clamp(min=1)


def cell_targets(margin: Tensor, valid: Tensor, height: int, width: int, cell: int) -> tuple[Tensor, Tensor]:
    """``(target [B, cell^2+1, h, w], cell_valid [B, h, w])`` for SuperPoint's 65-way head.

    ``margin``: float ``[B, H*W]`` (``superpoint_matchable``; matchable where > 0), ``valid``: bool
    ``[B, H*W]``. Channel ``c < cell^2`` is pixel ``(c // cell, c % cell)`` of the cell, as in
    ``scores.logits_to_scores``; the target is one-hot on the cell's matchable pixel of largest margin among
    those that are the maximum of their ``PEAK_WINDOW`` window (the first in raster order on an exact tie),
    or on the dustbin (last channel) where there is none. A cell counts only if all its pixels are valid.
    """
    b = margin.shape[0]
    grid = margin.reshape(b, 1, height, width)
    peak = grid == F.max_pool2d(grid, PEAK_WINDOW, stride=1, padding=PEAK_WINDOW // 2)
    cells = F.pixel_unshuffle(grid.masked_fill(~peak, float("-inf")), cell)
    best, where = cells.max(dim=1, keepdim=True)
    matchable = best > 0
    pixels = torch.zeros_like(cells).scatter_(1, where, matchable.to(cells.dtype))
    target = torch.cat([pixels, (~matchable).to(cells.dtype)], dim=1)
    cell_valid = F.pixel_unshuffle(valid.reshape(b, 1, height, width).float(), cell).amin(dim=1) > 0
    return target, cell_valid


def superpoint_keypoint_loss(logits: Tensor, target: Tensor, cell_valid: Tensor) -> Tensor:
    """Cross-entropy of the 65-way softmax against ``cell_targets``, over valid cells."""
    loss = -(target * logits.log_softmax(dim=1)).sum(dim=1)
    return (loss * cell_valid).sum() / cell_valid.sum().clamp(min=1)


def training_loss(
    model: ImageExtractor, views0: Tensor, views1: Tensor, H: Tensor, config: TrainingConfig
) -> tuple[Tensor, dict[str, float]]:
    """Total loss ``descriptor + keypoint_weight * keypoint`` of one batch, and its parts for logging."""
    batch, _, height, width = views0.shape
    out = model(torch.cat([views0, views1]))
    desc0, desc1 = out["descriptors"][:batch], out["descriptors"][batch:]
    desc = descriptor_loss(desc0, desc1, H, model.stride, config.temperature)
    valid = torch.cat([valid_pixels(H, height, width), valid_pixels(torch.linalg.inv(H), height, width)])
    tolerance = config.match_tolerance_px
    if model.stride == 1:
        positive = torch.cat(silk_matchable(desc0, desc1, H, tolerance))
        keypoint = silk_keypoint_loss(out["score_logits"], positive, valid)
    else:
        margin = torch.cat(superpoint_matchable(views0, views1, desc0, desc1, H, model.stride, tolerance))
        target, cell_valid = cell_targets(margin, valid, height, width, model.stride)
        positive = margin > 0
        keypoint = superpoint_keypoint_loss(out["score_logits"], target, cell_valid)
    total = desc + config.keypoint_weight * keypoint
    parts = {
        "loss": total.item(),
        "descriptor_loss": desc.item(),
        "keypoint_loss": keypoint.item(),
        "matchable_fraction": (positive.sum() / valid.sum().clamp(min=1)).item(),
    }
    return total, parts


# --- loop ---------------------------------------------------------------------------------------------------


def warmup_cosine(warmup_steps: int, total_steps: int) -> Callable[[int], float]:
    """LR factor after ``k`` scheduler steps: linear warm-up to 1, then cosine decay to 0 at the end."""

    def factor(k: int) -> float:
        if k < warmup_steps:
            return (k + 1) / warmup_steps
        progress = (k - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0)))

    return factor


def initial_model(extractor: str, seed: int) -> ImageExtractor:
    """The seeded random initialisation training starts from (global torch RNG left untouched).

    Convolutions get He-normal weights (fan-in, ReLU gain) and zero biases: PyTorch's default uniform
    initialisation shrinks activations layer after layer, which leaves SuperPoint (no normalisation layers)
    nearly unable to learn in a few hundred steps.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = new_image_extractor(extractor)
        for module in model.modules():
            if isinstance(module, torch.nn.Conv2d):
                torch.nn.init.kaiming_normal_(module.weight, nonlinearity="relu")
                torch.nn.init.zeros_(module.bias)
    return model


def trained_label(config: TrainingConfig, seed: int) -> str:
    """The ``weights_source`` of a model trained here."""
    return f"trained:einexus self-supervised homographic, {config.steps} steps, seed {seed}"


@deterministic_algorithms()
def train_image_extractor(
    extractor: str,
    images: TrainingImages,
    training: Mapping,
    seed: int,
    checkpoint: str | Path,
    *,
    device: str | torch.device = "cpu",
    on_log: StepCallback | None = None,
    run_id: str | None = None,
) -> ImageExtractor:
    """Train ``extractor`` from its seeded initialisation (or resume ``checkpoint``); return it in eval mode.

    ``training`` is the ``extractors.training`` config section. ``on_log(step, metrics)`` receives the mean
    losses of the last ``log_every`` steps (and of the remainder at the end), e.g. to log them to MLflow.
    The model's ``weights_source`` is set by ``trained_label``.
    """
    flat = resolve_training_config(training, extractor)
    config = TrainingConfig.from_dict(flat)
    device = torch.device(device)
    model = initial_model(extractor, seed).to(device)
    if config.crop % model.stride:
        raise EinexusError(
            f"{extractor}: training crop {config.crop} must be a multiple of its stride {model.stride}"
        )
    resume_config = {
        "extractor": extractor,
        "seed": seed,
        "training": flat,
        "images": images.fingerprint(),
        "device": device.type,
        "threads": torch.get_num_threads(),
    }
    model.train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, warmup_cosine(config.warmup_steps, config.steps))
    rng = np.random.default_rng([seed, 0])
    start = resume_or_start(checkpoint, model, optimizer, scheduler, resume_config, rng)
    window: list[dict[str, float]] = []
    progress = tqdm(
        range(start + 1, config.steps + 1),
        initial=start,
        total=config.steps,
        desc=f"train {extractor}",
        mininterval=float(os.environ.get("TQDM_MININTERVAL", 10)),
    )
    with progress:
        for step in progress:
            views0, views1, H = (t.to(device) for t in draw_batch(images, rng, config))
            loss, parts = training_loss(model, views0, views1, H, config)
            window.append({**parts, "lr": optimizer.param_groups[0]["lr"]})
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            if step % config.checkpoint_every == 0 or step == config.steps:
                save_checkpoint(checkpoint, model, optimizer, scheduler, resume_config, 0, step, rng, run_id)
            if step % config.log_every == 0 or step == config.steps:
                means = {key: float(np.mean([w[key] for w in window])) for key in window[0]}
                progress.set_postfix(loss=f"{means['loss']:.3f}", refresh=False)
                if on_log is not None:
                    on_log(step, means)
                window.clear()
    model.eval()
    model.weights_source = trained_label(config, seed)
    return model
