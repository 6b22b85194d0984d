"""Distillation stage: the teacher cache of an extractor, and a student per {representation, Δt, losses}."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import torch

from einexus.errors import EinexusError
from einexus.event_input import EventInput
from einexus.models.checkpoints import ImageExtractor
from einexus.models.event_extractor import DETECTOR_CHANNELS, NO_DILATION, STAGE_CHANNELS, EventExtractor
from einexus.models.registry import load_image_extractor
from einexus.models.student_init import student_init, teacher_student
from einexus.models.student_io import Student, StudentInfo, save_student
from einexus.options import Opt
from einexus.provenance import provenance
from einexus.tracking import job_run
from einexus.train.lfd import Curve, TrainParams, distil
from einexus.train.lfd_data import CacheParams, build_teacher_cache, read_teacher_cache
from einexus.train.losses import ABLATIONS
from einexus.train.precision import precision_for, warn_if_emulated
from einexus.train.views import ViewParams

# measure(step, student, info, validation) -> metrics: ``train.lfd.Curve.measure`` with the student's info
StudentMeasure = Callable[[int, Student, StudentInfo, dict[str, float]], dict[str, float]]


def _kind(stride: int) -> str:
    """Pooled (SuperPoint-like) and full-resolution (SiLK-, DISK-like) students differ in cost ~10x."""
    return "pooled" if stride > 1 else "full_resolution"


def per_extractor(setting: dict[str, int], name: str, stride: int) -> int:
    """``name``'s value of ``lfd.crop`` or ``lfd.views``: its own entry, else its kind's (``_kind``). A kind
    shares a cost, not a need: DISK's U-Net normalises over the image it sees, so its student needs wider
    crops than SiLK's local VGG."""
    return setting.get(name, setting[_kind(stride)])


def _new_student(teacher: ImageExtractor, name: str, lfd: dict, init: str) -> tuple[Student, dict, str]:
    """The untrained student of ``init``, the architecture fields of its ``StudentInfo``, and its label's
    word on where it started ("" for the authors' from scratch)."""
    if init == "teacher":
        fields = {
            "feat_channels": teacher.feature_channels,
            "detector_channels": DETECTOR_CHANNELS,  # not read: the teacher's own heads
            "stage_channels": STAGE_CHANNELS,
            "dilations": NO_DILATION,
        }
        return teacher_student(teacher, lfd["num_bins"]), fields, " from the teacher's weights"
    widths = lfd["student"][_kind(teacher.stride)]
    student = EventExtractor.for_teacher(
        teacher,
        lfd["num_bins"],
        stage_channels=tuple(widths["stage_channels"]),
        detector_channels=widths["detector_channels"],
        dilations=lfd["student"]["dilations"].get(name),  # extractors not listed: no dilation
    )
    fields = {
        "feat_channels": student.feat_channels,
        "detector_channels": student.detector_channels,
        "stage_channels": student.stage_channels,
        "dilations": student.dilations,
    }
    return student, fields, ""


def _dilated(architecture: dict) -> str:
    dilations = architecture["dilations"]
    return "" if dilations == NO_DILATION else f", dilations {list(map(list, dilations))}"


def _precision_note(precision: str) -> str:
    """The label's note of a lowered training precision: the weights it wrote are not float32 training's."""
    return "" if precision == "float32" else f" in {precision}"


def _max_dt_s(lfd: dict) -> float:
    return max([lfd["dt_ms"], *lfd["ablations"]["dt_ms"]]) / 1000.0


def teacher_cache_step(
    params: dict, extractor_file: Path, sequences: list[Path], out: Path, run_id: Path
) -> None:
    """Run the frozen teacher once over every training view and keep its outputs (``train.lfd_data``)."""
    name, teacher = load_image_extractor(extractor_file)
    lfd, ev = params["lfd"], params["evaluation"]
    crop, views = (per_extractor(lfd[key], name, teacher.stride) for key in ("crop", "views"))
    cache_params = CacheParams(
        views=ViewParams(crop, lfd["rotation_deg"], lfd["flips"]),
        num_views=views,
        val_frames_per_sequence=lfd["val_frames_per_sequence"],
        max_dt_s=_max_dt_s(lfd),
        batch=lfd["teacher_batch"],
        k=ev["k"],
        border=ev["border"],
        nms_radius=ev["nms_radius"],
        frame_crops=lfd["frame_teacher"].get(name),  # extractors not listed: the teacher sees crops
    )
    run_params = {"extractor": name, "weights_source": teacher.weights_source, **params}
    tags = {"rule": "lfd_teacher_cache", **provenance(params, params["seed"])}
    with job_run("extractors", f"teacher_cache/{name}", run_params, tags, run_id) as run:
        run.log_metrics(build_teacher_cache(teacher, name, sequences, out, cache_params, params["seed"]))


def lfd_step(
    params: dict,
    extractor_file: Path,
    cache_file: Annotated[Path, Opt(flag="--cache")],
    sequences: list[Path],
    representation: str,
    dt_ms: int,
    losses: str,
    out: Path,
    run_id: Path,
    *,
    measure: StudentMeasure | None = None,
    curve_every: int = 0,
    rule: str = "lfd",
) -> None:
    """Distil one student from the cached teacher and save it with ``student_io.save_student``.

    An interrupted job resumes from ``<out>.ckpt``; the checkpoint is removed once the student is saved, so
    that a later forced rerun trains afresh instead of reloading a finished run. ``measure``, if given, is a
    curve's measurement at step 0 and every ``curve_every`` steps (``train.lfd.Curve``); it changes nothing
    of the training. ``rule``: the MLflow run's ``rule`` tag.
    """
    if losses not in ABLATIONS:
        raise EinexusError(f"unknown loss set {losses!r}; expected one of {', '.join(ABLATIONS)}")
    name, teacher = load_image_extractor(extractor_file)
    cache = read_teacher_cache(cache_file)
    if cache.extractor != name or cache.weights_source != teacher.weights_source:
        raise EinexusError(
            f"{cache_file}: cache of {cache.extractor} ({cache.weights_source}), but the teacher is {name} "
            f"({teacher.weights_source}); rebuild the cache"
        )
    lfd, ev = params["lfd"], params["evaluation"]
    event_input = EventInput(representation, lfd["num_bins"], dt_ms, ev["event_mask_quirk"])
    init = student_init(lfd["student"]["init"], name)
    train = TrainParams(
        losses=ABLATIONS[losses],
        epochs=lfd["epochs"],
        batch=lfd["batch"],
        lr=lfd["student"]["finetune_lr"] if init == "teacher" else lfd["lr"],
        weight_decay=lfd["weight_decay"],
        checkpoint_every=lfd["checkpoint_every"],
        k=ev["k"],
        border=ev["border"],
        nms_radius=ev["nms_radius"],
        precision=precision_for(lfd["precision"], name),
    )
    warn_if_emulated(train.precision, name)
    seed = params["seed"]
    torch.manual_seed(seed)  # the same initial student for every ablation of one extractor
    steps = train.epochs * (cache.num_views // train.batch)
    student, architecture, start = _new_student(teacher, name, lfd, init)
    info = StudentInfo(
        extractor=name,
        teacher_source=teacher.weights_source,
        student_source=f"trained:einexus LFD{start}, {steps} steps{_precision_note(train.precision)}, "
        f"seed {seed}{_dilated(architecture)}",
        representation=representation,
        num_bins=lfd["num_bins"],
        dt_ms=dt_ms,
        losses=ABLATIONS[losses],
        stride=teacher.stride,
        descriptor_dim=teacher.descriptor_dim,
        init=init,
        **architecture,
    )
    run_params = {
        "extractor": name,
        "representation": representation,
        "dt_ms": dt_ms,
        "losses": losses,
        "student_init": init,
        "precision": train.precision,
        "weights_source": teacher.weights_source,
        "student_source": info.student_source,
        "threads": torch.get_num_threads(),
        **params,
    }
    tags = {"rule": rule, **provenance(params, seed)}
    checkpoint = out.with_name(out.name + ".ckpt")
    curve = None
    if measure is not None:
        curve = Curve(curve_every, lambda step, model, validation: measure(step, model, info, validation))
    with job_run("lfd", f"{name}/{out.stem}", run_params, tags, run_id) as run:
        final = distil(
            student, cache, sequences, event_input, train, seed, checkpoint, run_params, run.log_steps, curve
        )
        run.log_metrics({f"final_{k}": v for k, v in final.items()}, steps)
        save_student(student, info, out)
        checkpoint.unlink(missing_ok=True)
