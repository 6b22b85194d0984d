"""Distillation data: same-time event/image frames, and the cache of the frozen teacher's outputs.

The teacher E_I is frozen, so its outputs on the training views never change. They are computed once per
extractor (``build_teacher_cache``) and shared by every student distilled from it: the representation, Δt
and loss ablations only change the student's input and objective, never the target. The cache holds, per
view, the frame it was cut from, its affine map (``train.views``), the image crop and the teacher's
``features``, ``scores`` and ``descriptors`` (float16), plus the teacher's keypoints and descriptors on the
full validation frames.

Where the targets depend on the whole image (``CacheParams.frame_crops``; DISK and SuperPoint in the
default config), the teacher sees the whole rotated frame once per ``frame_crops`` views and each view's
targets are cut from that output (``train.views.sample_frame_views``), as the teacher sees frames at
evaluation. Otherwise it sees each crop alone: exact for a local teacher (SiLK), and for DISK about 50x
cheaper than a frame at a 48 px crop.

Frames: every image of a training sequence whose longest event window (``max_dt_s``) starts after the first
event. The last ``val_frames_per_sequence`` of each sequence are held out for validation, after a gap of
``max_dt_s`` so that no training event window overlaps a validation one.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch
from tqdm import tqdm

from einexus.data.h5 import open_h5, read, require
from einexus.data.sequence import Sequence
from einexus.errors import DataError, EinexusError
from einexus.features import Features, extract_features
from einexus.io import atomic_h5
from einexus.models.checkpoints import ImageExtractor
from einexus.train.views import ViewParams, sample_frame_views, sample_view, warp_image

TEACHER_KEYS = ("features", "scores", "descriptors")
CACHE_FORMAT = "einexus-lfd-teacher-cache"


@dataclass(frozen=True)
class Frame:
    sequence: int  # index into the list of training sequences
    image_index: int
    t: float


@dataclass(frozen=True)
class CacheParams:
    views: ViewParams
    num_views: int
    val_frames_per_sequence: int
    max_dt_s: float  # the longest training Δt: every frame must have that much event history
    batch: int  # teacher forward batch of crops seen alone (a whole frame is one forward)
    k: int
    border: int
    nms_radius: int
    frame_crops: int | None = None  # crops per whole-frame teacher pass; None: the teacher sees each crop


def split_frames(sequences: list[Sequence], max_dt_s: float, val_per_sequence: int) -> tuple[list, list]:
    """``(train, val)`` frames of the training sequences (module docstring)."""
    train: list[Frame] = []
    val: list[Frame] = []
    for s, seq in enumerate(sequences):
        usable = [i for i, t in enumerate(seq.image_t) if t - max_dt_s >= seq.first_event_t]
        if len(usable) <= val_per_sequence:
            raise DataError(seq.path, f"only {len(usable)} frames have {max_dt_s:g} s of events before them")
        held = usable[len(usable) - val_per_sequence :] if val_per_sequence else []
        val += [Frame(s, i, float(seq.image_t[i])) for i in held]
        cutoff = seq.image_t[held[0]] - max_dt_s if held else np.inf
        train += [Frame(s, i, float(seq.image_t[i])) for i in usable if seq.image_t[i] < cutoff]
    if not train:
        raise EinexusError("no training frames left after holding out the validation frames")
    return train, val


def _image_tensor(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(image, dtype=np.float32) / 255.0)[:, None]


def _crop_batches(
    teacher: ImageExtractor,
    sequences: list[Sequence],
    chosen: list[Frame],
    affines: np.ndarray,
    params: CacheParams,
) -> Iterator[tuple[np.ndarray, dict[str, torch.Tensor]]]:
    """``(image crops, teacher outputs)`` per batch of views, the teacher seeing each crop alone."""
    crop = params.views.crop
    for start in range(0, len(chosen), params.batch):
        stop = min(start + params.batch, len(chosen))
        crops = np.stack(
            [
                warp_image(sequences[f.sequence].image(f.image_index), affines[k], crop)
                for k, f in zip(range(start, stop), chosen[start:stop], strict=True)
            ]
        )
        with torch.inference_mode():
            yield crops, teacher(_image_tensor(crops))


def _frame_batches(
    teacher: ImageExtractor, sequences: list[Sequence], canvases: list[tuple], params: CacheParams
) -> Iterator[tuple[np.ndarray, dict[str, torch.Tensor]]]:
    """``(image crops, teacher outputs)`` per canvas: the teacher sees the whole warped frame, then every
    output map is cut at the canvas's crops (``train.views.sample_frame_views``)."""
    crop = params.views.crop
    for frame, canvas, size, offsets in canvases:
        image = warp_image(sequences[frame.sequence].image(frame.image_index), canvas, size)
        with torch.inference_mode():
            out = teacher(_image_tensor(image[None]))
        crops = np.stack([image[y : y + crop, x : x + crop] for x, y in offsets])
        cut = {}
        for key in TEACHER_KEYS:
            scale = size[1] // out[key].shape[-2]  # 1, or the stride for maps at cell resolution
            side = crop // scale
            cut[key] = torch.cat(
                [out[key][..., y // scale :, x // scale :][..., :side, :side] for x, y in offsets]
            )
        yield crops, cut


def _write_views(
    h5: h5py.File,
    teacher: ImageExtractor,
    sequences: list[Sequence],
    frames: list[Frame],
    params: CacheParams,
    rng: np.random.Generator,
) -> None:
    n, crop = params.num_views, params.views.crop
    width, height = sequences[0].width, sequences[0].height
    per_frame = params.frame_crops or 1
    passes = math.ceil(n / per_frame)
    order = np.concatenate([rng.permutation(len(frames)) for _ in range(math.ceil(passes / len(frames)))])
    passed = [frames[i] for i in order[:passes]]
    if params.frame_crops is None:
        chosen = passed
        affines = np.stack([sample_view(rng, width, height, params.views) for _ in chosen])
        batches = _crop_batches(teacher, sequences, chosen, affines, params)
    else:
        canvases, views = [], []
        for frame in passed:
            canvas, size, crop_views, offsets = sample_frame_views(
                rng, width, height, params.views, per_frame, teacher.stride
            )
            canvases.append((frame, canvas, size, offsets))
            views.append(crop_views)
        chosen = [frame for frame in passed for _ in range(per_frame)][:n]
        affines = np.concatenate(views)[:n]
        batches = _frame_batches(teacher, sequences, canvases, params)
    h5["views/sequence"] = np.array([f.sequence for f in chosen], dtype=np.int32)
    h5["views/image_index"] = np.array([f.image_index for f in chosen], dtype=np.int64)
    h5["views/t"] = np.array([f.t for f in chosen], dtype=np.float64)
    h5["views/affine"] = affines
    images = h5.create_dataset("views/image", (n, crop, crop), dtype=np.uint8)
    outputs: dict[str, h5py.Dataset] = {}
    start = 0
    total = passes if params.frame_crops else math.ceil(n / params.batch)
    for crops, out in tqdm(batches, desc="teacher views", unit="batch", total=total):
        stop = min(start + len(crops), n)
        images[start:stop] = crops[: stop - start]
        for key in TEACHER_KEYS:
            value = out[key][: stop - start].numpy().astype(np.float16)
            if key not in outputs:
                outputs[key] = h5.create_dataset(
                    f"teacher/{key}", (n, *value.shape[1:]), dtype=np.float16, chunks=(1, *value.shape[1:])
                )
            outputs[key][start:stop] = value
        start = stop


def _write_val(
    h5: h5py.File,
    teacher: ImageExtractor,
    sequences: list[Sequence],
    frames: list[Frame],
    params: CacheParams,
) -> None:
    h5["val/sequence"] = np.array([f.sequence for f in frames], dtype=np.int32)
    h5["val/image_index"] = np.array([f.image_index for f in frames], dtype=np.int64)
    h5["val/t"] = np.array([f.t for f in frames], dtype=np.float64)
    keypoints, descriptors, offsets = [], [], [0]
    for f in tqdm(frames, desc="teacher val frames", unit="frame"):
        with torch.inference_mode():
            out = teacher(_image_tensor(sequences[f.sequence].image(f.image_index)[None]))
        feats = extract_features(out, teacher.stride, params.k, params.border, params.nms_radius)
        keypoints.append(feats.keypoints)
        descriptors.append(feats.descriptors)
        offsets.append(offsets[-1] + len(feats.keypoints))
    h5["val/keypoints"] = np.concatenate(keypoints) if keypoints else np.zeros((0, 2), np.float32)
    dim = teacher.descriptor_dim
    h5["val/descriptors"] = np.concatenate(descriptors) if descriptors else np.zeros((0, dim), np.float32)
    h5["val/offsets"] = np.array(offsets, dtype=np.int64)


def build_teacher_cache(
    teacher: ImageExtractor,
    extractor: str,
    sequence_paths: list[Path],
    out: Path,
    params: CacheParams,
    seed: int,
) -> dict[str, float]:
    """Write the teacher cache for ``extractor`` atomically; return its statistics for MLflow."""
    rng = np.random.default_rng(seed)
    with contextlib.ExitStack() as stack:
        sequences = [stack.enter_context(Sequence.open(p)) for p in sequence_paths]
        if len({(s.width, s.height) for s in sequences}) != 1:
            raise EinexusError("training sequences differ in size; distillation needs one sensor size")
        train, val = split_frames(sequences, params.max_dt_s, params.val_frames_per_sequence)
        with atomic_h5(out) as h5:
            h5.attrs.update(
                {
                    "format": CACHE_FORMAT,
                    "extractor": extractor,
                    "weights_source": teacher.weights_source,
                    "stride": teacher.stride,
                    "crop": params.views.crop,
                    "sequences": [str(p) for p in sequence_paths],
                    "width": sequences[0].width,
                    "height": sequences[0].height,
                }
            )
            _write_views(h5, teacher, sequences, train, params, rng)
            _write_val(h5, teacher, sequences, val, params)
    return {"num_views": params.num_views, "num_train_frames": len(train), "num_val_frames": len(val)}


@dataclass
class TeacherCache:
    """The cache read back whole (it is small enough at every preset's crop and view count)."""

    extractor: str
    weights_source: str
    stride: int
    crop: int
    width: int
    height: int
    sequences: list[str]
    view_sequence: np.ndarray
    view_image_index: np.ndarray
    view_t: np.ndarray
    affine: np.ndarray
    targets: dict[str, np.ndarray]  # TEACHER_KEYS -> float16 (V, ...)
    val_sequence: np.ndarray
    val_image_index: np.ndarray
    val_t: np.ndarray
    val_features: list[Features]

    @property
    def num_views(self) -> int:
        return len(self.affine)


def read_teacher_cache(path: str | Path) -> TeacherCache:
    """Load a cache written by ``build_teacher_cache``; one-line DataError if it is damaged or foreign."""
    with open_h5(path) as h5:
        if h5.attrs.get("format") != CACHE_FORMAT:
            raise DataError(path, f"not a teacher cache (expected format '{CACHE_FORMAT}')")
        offsets = read(require(h5, "val/offsets", ndim=1))
        keypoints = read(require(h5, "val/keypoints", ndim=2, trailing=(2,)))
        descriptors = read(require(h5, "val/descriptors", ndim=2))
        val = [
            Features(keypoints[a:b], np.ones(b - a, np.float32), descriptors[a:b])
            for a, b in zip(offsets[:-1], offsets[1:], strict=True)
        ]
        attrs = h5.attrs
        return TeacherCache(
            extractor=str(attrs["extractor"]),
            weights_source=str(attrs["weights_source"]),
            stride=int(attrs["stride"]),
            crop=int(attrs["crop"]),
            width=int(attrs["width"]),
            height=int(attrs["height"]),
            sequences=[str(s) for s in attrs["sequences"]],
            view_sequence=read(require(h5, "views/sequence", ndim=1)),
            view_image_index=read(require(h5, "views/image_index", ndim=1)),
            view_t=read(require(h5, "views/t", ndim=1)),
            affine=read(require(h5, "views/affine", ndim=3, trailing=(2, 3))),
            targets={key: read(require(h5, f"teacher/{key}", ndim=4)) for key in TEACHER_KEYS},
            val_sequence=read(require(h5, "val/sequence", ndim=1)),
            val_image_index=read(require(h5, "val/image_index", ndim=1)),
            val_t=read(require(h5, "val/t", ndim=1)),
            val_features=val,
        )
