"""Local Feature Distillation: train the event student E_E on cached views of its frozen teacher E_I.

Each step draws ``batch`` views, feeds the student their warped event tensors and minimises the enabled LFD
terms (``train.losses``) against the cached teacher outputs; the loss mask is the view's event mask (pixels
that saw at least one event). The view order of epoch ``e`` is a permutation seeded by ``(seed, e)``, so a
resumed run draws exactly the batches the interrupted one would have. AdamW with a cosine schedule over all
steps. After each epoch the student is validated on the held-out full frames: Repeatability@1 and VDA@1
against the teacher's keypoints on the image, the paper's similarity measures. A ``Curve``, if given, also
validates at step 0 and every ``Curve.every`` steps and hands each validation to ``Curve.measure`` (a curve
against steps); the training itself is the same with or without one.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from einexus.data.sequence import Sequence
from einexus.errors import EinexusError
from einexus.event_input import EventInput
from einexus.features import extract_features
from einexus.metrics import descriptor_angle_deg, nearest_neighbour_pairs, repeatability
from einexus.models.event_extractor import EventExtractor
from einexus.models.student_io import Student
from einexus.train.checkpointing import deterministic_algorithms, resume_or_start, save_checkpoint
from einexus.train.lfd_data import TeacherCache
from einexus.train.losses import lfd_loss
from einexus.train.precision import autocast
from einexus.train.score_prior import logit_statistics
from einexus.train.views import warp_mask, warp_tensor


@dataclass(frozen=True)
class TrainParams:
    losses: tuple[str, ...]
    epochs: int
    batch: int
    lr: float
    weight_decay: float
    checkpoint_every: int
    k: int
    border: int
    nms_radius: int
    precision: str = "float32"  # the training steps' autocast dtype (PRECISIONS); validation stays float32


@dataclass(frozen=True)
class Curve:
    """Validations along the training: at step 0 (of a fresh start), every ``every`` steps and the last.

    ``measure(step, student, validation)`` gets each validation (``validate``'s metrics) with the student in
    eval mode, and returns more metrics to log with it at that step (e.g. a test evaluation). A checkpoint
    is written after each, so a resumed run repeats none of them.
    """

    every: int
    measure: Callable[[int, Student, dict[str, float]], dict[str, float]]

    def __post_init__(self) -> None:
        if self.every < 1:
            raise EinexusError(f"a curve's validations must be at least 1 step apart, not {self.every}")

    def point(self, step: int, student: Student, validation: dict[str, float]) -> dict[str, float]:
        """``validation`` under ``CURVE_PREFIX`` and ``measure``'s metrics, the student back in training."""
        student.eval()
        try:
            with torch.inference_mode():
                extra = self.measure(step, student, dict(validation))
        finally:
            student.train()
        return {**{CURVE_PREFIX + k: v for k, v in validation.items()}, **extra}


# A curve's validations are logged at their step, the epoch validations at their epoch: other names.
CURVE_PREFIX = "curve_"


def view_inputs(
    cache: TeacherCache, sequences: list[Sequence], event_input: EventInput
) -> tuple[np.ndarray, np.ndarray]:
    """Student inputs (float16 ``[V, C, c, c]``) and loss masks (bool ``[V, 1, c, c]``) of every cached view.

    The representation is built once per frame on the full frame and warped into each of its views.
    """
    n, c = cache.num_views, cache.crop
    inputs = np.zeros((n, event_input.num_bins, c, c), dtype=np.float16)
    masks = np.zeros((n, 1, c, c), dtype=bool)
    frames: dict[tuple[int, int], list[int]] = {}
    for v, key in enumerate(zip(cache.view_sequence.tolist(), cache.view_image_index.tolist(), strict=True)):
        frames.setdefault(key, []).append(v)
    for (s, i), views in tqdm(frames.items(), desc="event views", unit="frame"):
        tensor, mask = event_input.tensor_and_mask(sequences[s], float(sequences[s].image_t[i]))
        for v in views:
            inputs[v] = warp_tensor(tensor, cache.affine[v], c)
            masks[v, 0] = warp_mask(mask, cache.affine[v], c)
    return inputs, masks


def validate(
    student: Student,
    cache: TeacherCache,
    sequences: list[Sequence],
    event_input: EventInput,
    params: TrainParams,
) -> dict[str, float]:
    """Mean Repeatability@1 and VDA@1 of the student on events vs. the teacher on images (val frames)."""
    if len(cache.val_features) == 0:
        return {}
    student.eval()
    reps, vdas = [], []
    for s, i, teacher in zip(cache.val_sequence, cache.val_image_index, cache.val_features, strict=True):
        seq = sequences[int(s)]
        tensor, mask = event_input.tensor_and_mask(seq, float(seq.image_t[int(i)]))
        with torch.inference_mode():
            out = student(torch.from_numpy(tensor)[None])
        ours = extract_features(
            out, student.stride, params.k, params.border, params.nms_radius, mask=torch.from_numpy(mask)
        )
        reps.append(repeatability(ours.keypoints, teacher.keypoints, 1.0))
        a, b = nearest_neighbour_pairs(ours.keypoints, teacher.keypoints, 1.0)
        if len(a):
            vdas.append(descriptor_angle_deg(ours.descriptors[a], teacher.descriptors[b]))
    student.train()
    return {"val_repeatability@1": float(np.mean(reps)), "val_vda@1": float(np.mean(vdas)) if vdas else 180.0}


@deterministic_algorithms()
def train_student(
    student: Student,
    cache: TeacherCache,
    inputs: np.ndarray,
    masks: np.ndarray,
    params: TrainParams,
    seed: int,
    checkpoint: Path,
    config: dict,
    log: Callable[[list[tuple[int, dict[str, float]]]], None],
    validate_epoch: Callable[[], dict[str, float]],
    curve: Curve | None = None,
) -> dict[str, float]:
    """Run (or resume) the distillation; ``log([(step, metrics), ...])`` gets losses and epoch validations,
    and a ``curve``'s points (``Curve``) at their steps.

    Returns the last step's losses and the last validation.
    """
    num_views = len(inputs)
    if num_views < params.batch:
        raise EinexusError(f"{num_views} cached views are fewer than one batch of {params.batch}")
    steps_per_epoch = num_views // params.batch
    total = params.epochs * steps_per_epoch
    optimizer = torch.optim.AdamW(student.parameters(), lr=params.lr, weight_decay=params.weight_decay)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=total)
    start = resume_or_start(checkpoint, student, optimizer, scheduler, config, None)
    student.train()
    last: dict[str, float] = {}
    val: dict[str, float] = {}
    pending: list[tuple[int, dict[str, float]]] = []
    if curve is not None and start == 0:
        pending.append((0, curve.point(0, student, validate_epoch())))
    progress = tqdm(range(start, total), desc=f"LFD {student.name}", unit="step", initial=start, total=total)
    for step in progress:
        epoch, position = divmod(step, steps_per_epoch)
        order = np.random.default_rng([seed, epoch]).permutation(num_views)
        index = np.sort(order[position * params.batch : (position + 1) * params.batch])
        target = {
            key: torch.from_numpy(value[index].astype(np.float32)) for key, value in cache.targets.items()
        }
        with autocast(params.precision):
            out = student(torch.from_numpy(inputs[index].astype(np.float32)))
            loss, parts = lfd_loss(out, target, torch.from_numpy(masks[index]), enabled=params.losses)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        scheduler.step()
        last = {"loss": float(loss.detach()), **{f"loss_{k}": float(v.detach()) for k, v in parts.items()}}
        pending.append((step + 1, {**last, "lr": scheduler.get_last_lr()[0]}))
        epoch_done = (step + 1) % steps_per_epoch == 0
        if epoch_done:
            val = validate_epoch()
            pending.append((epoch + 1, {**val, "epoch": epoch + 1}))
        on_curve = curve is not None and ((step + 1) % curve.every == 0 or step + 1 == total)
        if on_curve:
            assert curve is not None
            pending.append(
                (step + 1, curve.point(step + 1, student, val if epoch_done else validate_epoch()))
            )
        if epoch_done or on_curve or (step + 1) % params.checkpoint_every == 0:
            save_checkpoint(checkpoint, student, optimizer, scheduler, config, epoch, step + 1, None, None)
            log(pending)  # what is logged is what a resumed run will not repeat
            pending = []
    return {**last, **(val or validate_epoch())}


def distil(
    student: Student,
    cache: TeacherCache,
    sequence_paths: list[Path],
    event_input: EventInput,
    params: TrainParams,
    seed: int,
    checkpoint: Path,
    config: dict,
    log: Callable[[list[tuple[int, dict[str, float]]]], None],
    curve: Curve | None = None,
) -> dict[str, float]:
    """Build the views' event inputs from the training sequences, then train (``train_student``, with the
    ``curve``, if any).

    ``sequence_paths`` must be the sequences the cache was cut from, in the same order.
    """
    if [Path(p).name for p in sequence_paths] != [Path(p).name for p in cache.sequences]:
        raise EinexusError(
            f"the teacher cache was built from {', '.join(cache.sequences)}, not from "
            f"{', '.join(map(str, sequence_paths))}"
        )
    with contextlib.ExitStack() as stack:
        sequences = [stack.enter_context(Sequence.open(p)) for p in sequence_paths]
        inputs, masks = view_inputs(cache, sequences, event_input)
        if isinstance(student, EventExtractor):  # a teacher-initialised student keeps its teacher's detector
            student.set_score_statistics(*logit_statistics(cache.targets["scores"], masks, student.stride))
        log([(0, {"event_pixel_fraction": float(masks.mean())})])
        return train_student(
            student,
            cache,
            inputs,
            masks,
            params,
            seed,
            checkpoint,
            {**config, "train": asdict(params), "input": asdict(event_input)},
            log,
            lambda: validate(student, cache, sequences, event_input, params),
            curve,
        )
