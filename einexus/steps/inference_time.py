"""Per-pair latency of Ours with each image extractor and matcher, split as the supplement's table splits it.

The three stages of one pair:

* ``data_processing_ms``: the window's events read from the sequence file, their event representation
  and the event mask (what an event camera pipeline must do before any network runs);
* ``extractor_ms``: E_E on the event tensor and E_I on the frame, each with detection (border, NMS, top-k)
  and descriptor sampling;
* ``matcher_ms``: MNN (dual-softmax check) or LightGlue on the two feature sets.

An event-to-video baseline is timed the same way, with the extractor the paper pairs it with
(``inference_time.baselines``) and the Image-Image LightGlue: data processing is the 5-bin voxel grid of the
events since the previous frame; extractor is one recurrent step of the network (from the state that the
previous frame left) and E_I on its reconstruction, plus E_I on the other frame.

Each stage is called ``warmup`` times, then timed ``repeats`` times per pair (CUDA synchronised when the
models run there), and the table reports the median over all pairs and repeats. The models run on
``extractors.device``; MNN runs where evaluation runs it, on the CPU.
"""

from __future__ import annotations

import collections.abc
import contextlib
import dataclasses
import re
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar

import numpy as np
import pandas as pd
import torch

from einexus.data.sequence import Sequence, open_sequences
from einexus.device import device_label, resolve_device
from einexus.errors import EinexusError
from einexus.evaluate.jobs import IMAGE_IMAGE, OURS, JobModels, image_size_of, read_rpe_pairs
from einexus.features import (
    DetectionConfig,
    Features,
    MatcherConfig,
    event_tensor,
    extract_features,
    image_features,
    model_outputs,
    student_input,
)
from einexus.models.lightglue import LightGlueMatcher
from einexus.models.reconstruction import Reconstructor, load_reconstructor
from einexus.names import BASELINE_DISPLAY_NAMES, BASELINES
from einexus.options import Opt
from einexus.pairs_file import evenly
from einexus.provenance import provenance
from einexus.reconstruct import to_uint8, window_voxel
from einexus.report.inference_time import STAGES, write_inference_table
from einexus.tracking import job_run

T = TypeVar("T")


@dataclass(frozen=True)
class Timing:
    warmup: int
    repeats: int
    device: torch.device

    def __post_init__(self) -> None:
        if self.warmup < 0 or self.repeats < 1:
            raise EinexusError(
                f"inference_time: warmup must be >= 0 and repeats >= 1, got {self.warmup}, {self.repeats}"
            )

    def measure(self, fn: Callable[[], T]) -> tuple[list[float], T]:
        """Wall times of ``repeats`` calls after ``warmup`` calls, in ms, and the last result."""
        for _ in range(self.warmup):
            fn()
        times, result = [], None
        for _ in range(self.repeats):
            start = time.perf_counter()
            result = fn()
            if self.device.type == "cuda":
                torch.cuda.synchronize(self.device)
            times.append((time.perf_counter() - start) * 1000.0)
        assert result is not None
        return times, result


def pair_latency(
    models: JobModels,
    seq: Sequence,
    event_t: float,
    image_index: int,
    detection: DetectionConfig,
    timing: Timing,
) -> dict[str, list[float]]:
    """The three stages' times of one pair (``module docstring``), in ms, each ``timing.repeats`` long."""
    info = models.info
    assert models.student is not None and info is not None
    event_input = student_input(info, info.dt_ms, detection)
    window = event_input.window(event_t)
    frame = seq.image(image_index)
    h, w = seq.height, seq.width

    def data() -> tuple[torch.Tensor, np.ndarray]:
        ev = seq.events_between(*window)
        return event_tensor(event_input, ev, window, h, w), event_input.mask(ev, h, w)

    data_ms, (batch, mask) = timing.measure(data)

    def extract() -> tuple[Features, Features]:
        out = model_outputs(models.student, batch)
        stride = int(models.student.stride)
        f0 = extract_features(out, stride, detection.k, detection.border, detection.nms_radius, mask=mask)
        return f0, image_features(models.teacher, frame, detection)

    extractor_ms, (f0, f1) = timing.measure(extract)
    matcher_ms, _ = timing.measure(lambda: models.matcher.match(f0, f1))
    return dict(zip(STAGES, (data_ms, extractor_ms, matcher_ms), strict=True))


def baseline_pair_latency(
    models: JobModels,
    network: Reconstructor,
    seq: Sequence,
    image0_index: int,
    image1_index: int,
    detection: DetectionConfig,
    timing: Timing,
) -> dict[str, list[float]]:
    """The three stages of one pair for a reconstruction baseline (``module docstring``), in ms."""
    h, w = seq.height, seq.width
    device = next(network.parameters()).device
    times = seq.image_t

    def voxels(index: int) -> torch.Tensor:
        ev = seq.events_between(float(times[max(index - 1, 0)]), float(times[index]))
        grid = window_voxel((ev.x, ev.y, ev.t, ev.p), network.num_bins, h, w, network.normalize_voxels)
        return torch.from_numpy(grid)[None].to(device)

    with torch.no_grad():
        _, state = network(voxels(max(image0_index - 1, 0)), None)  # the state the previous frame left
    data_ms, batch = timing.measure(lambda: voxels(image0_index))
    frame = seq.image(image1_index)

    def extract() -> tuple[Features, Features]:
        with torch.no_grad():
            image, _ = network(batch, state)
        reconstruction = to_uint8(image[0, 0].cpu().numpy())
        return image_features(models.teacher, reconstruction, detection), image_features(
            models.teacher, frame, detection
        )

    extractor_ms, (f0, f1) = timing.measure(extract)
    matcher_ms, _ = timing.measure(lambda: models.matcher.match(f0, f1))
    return dict(zip(STAGES, (data_ms, extractor_ms, matcher_ms), strict=True))


def pipeline_row(
    models: JobModels,
    seqs: dict[str, Sequence],
    pairs: pd.DataFrame,
    detection: DetectionConfig,
    timing: Timing,
    network: Reconstructor | None = None,
) -> dict[str, Any]:
    """One table row: the median of each stage over all pairs and repeats, and what was timed.

    ``network``: time that reconstruction baseline (``models`` then hold its E_I and matcher), not Ours.
    """
    times: dict[str, list[float]] = {s: [] for s in STAGES}
    for rec in pairs.to_dict("records"):
        seq, image1 = seqs[rec["sequence"]], int(rec["image1_index"])
        if network is None:
            one = pair_latency(models, seq, float(rec["event_t"]), image1, detection, timing)
        else:
            one = baseline_pair_latency(
                models, network, seq, int(rec["image0_index"]), image1, detection, timing
            )
        for stage, values in one.items():
            times[stage].extend(values)
    matcher_source = "" if models.matcher_info is None else models.matcher_info.matcher_source
    if network is None:
        assert models.info is not None
        method, event_source = OURS, models.info.student_source
    else:
        method, event_source = BASELINE_DISPLAY_NAMES[network.name], network.weights_source
    return {
        "method": method,
        "extractor": models.extractor,
        "matcher": models.matcher.name,
        **{stage: statistics.median(values) for stage, values in times.items()},
        "teacher_source": models.teacher.weights_source,
        "student_source": event_source,
        "matcher_source": matcher_source,
    }


def _to_device(models: JobModels, device: torch.device) -> JobModels:
    models.teacher.to(device).eval()
    if models.student is not None:
        models.student.to(device).eval()
    if isinstance(models.matcher, LightGlueMatcher):
        models.matcher.model.to(device)
    return models


def _slug(row: dict[str, Any]) -> str:
    """An MLflow-safe metric prefix for a row, e.g. ``superpoint_lg_f_s`` (``e2vid_superpoint_mnn``)."""
    method = "" if row["method"] == OURS else row["method"]
    return re.sub(r"[^a-z0-9]+", "_", f"{method} {row['extractor']} {row['matcher']}".lower()).strip("_")


@dataclass(frozen=True)
class BaselineFiles:
    """What one baseline is timed with: its network's weights, E_I and the Image-Image LightGlue."""

    method: str
    weights: Path
    extractor_file: Path
    matcher_file: Path


def inference_time_step(
    params: dict,
    extractor_files: list[Path],
    student_files: Annotated[list[Path], Opt("one per extractor file", flag="--students")],
    matcher_files: Annotated[list[Path], "each student's LightGlue"],
    pairs: Path,
    sequences: list[Path],
    out: Path,
    markdown: Path,
    run_id: Path,
    baselines: Annotated[collections.abc.Sequence[str], Opt("baselines to time", choices=BASELINES)] = (),
    baseline_weights: Annotated[collections.abc.Sequence[Path], "one per baseline"] = (),
    baseline_extractor_files: Annotated[collections.abc.Sequence[Path], "one per baseline"] = (),
    baseline_matcher_files: Annotated[collections.abc.Sequence[Path], "Image-Image LightGlue"] = (),
) -> None:
    """Time Ours with MNN and with LightGlue for each (extractor, student, LightGlue) triple, and each
    baseline of ``baselines`` (with its weights, image extractor and Image-Image LightGlue, by position)
    with MNN and that LightGlue; the configured baselines without files are rows that say they were not
    run."""
    per_baseline = (baselines, baseline_weights, baseline_extractor_files, baseline_matcher_files)
    if len({len(values) for values in per_baseline}) != 1:
        raise EinexusError("inference-time: give one weights, extractor and LightGlue file per baseline")
    timed_baselines = [BaselineFiles(*files) for files in zip(*per_baseline, strict=True)]
    if not len(extractor_files) == len(student_files) == len(matcher_files) > 0:
        raise EinexusError(
            "inference-time: give one student and one LightGlue file per extractor file, got "
            f"{len(extractor_files)}, {len(student_files)} and {len(matcher_files)}"
        )
    evaluation = params["evaluation"]
    cfg = params["inference_time"]
    device = resolve_device(params["extractors"]["device"])
    timing = Timing(int(cfg["warmup"]), int(cfg["repeats"]), device)
    detection = DetectionConfig.from_params(evaluation)
    seed = params.get("seed")
    tags = {"rule": "table_inference_time", **provenance(params, seed)}
    run_params = {
        "task": "inference_time",
        "device": device_label(device),
        "threads": torch.get_num_threads(),
        "seed": seed,
        "evaluation": evaluation,
        "inference_time": cfg,
    }
    rows = []
    with contextlib.ExitStack() as stack:
        seqs = open_sequences(stack, sequences)
        table = evenly(read_rpe_pairs(Path(pairs), seqs), int(cfg["num_pairs"]))
        size = image_size_of(seqs)
        with job_run("evaluate", "inference_time", run_params, tags, run_id) as run:
            for teacher, student, lightglue in zip(
                extractor_files, student_files, matcher_files, strict=True
            ):
                with_lightglue = JobModels.load(evaluation, "rpe", OURS, teacher, student, lightglue, size)
                with_mnn = dataclasses.replace(
                    with_lightglue, matcher=MatcherConfig.from_params(evaluation), matcher_info=None
                )
                for models in (with_mnn, with_lightglue):
                    row = pipeline_row(_to_device(models, device), seqs, table, detection, timing)
                    rows.append(row | {"device": device_label(device), "num_pairs": len(table)})
                    run.log_metrics({f"{_slug(row)}_{s}": row[s] for s in STAGES})
            for files in timed_baselines:
                network, _ = load_reconstructor(files.method, files.weights)
                network.to(device)
                with_lightglue = JobModels.load(
                    evaluation, "rpe", IMAGE_IMAGE, files.extractor_file, None, files.matcher_file, size
                )
                with_mnn = dataclasses.replace(
                    with_lightglue, matcher=MatcherConfig.from_params(evaluation), matcher_info=None
                )
                for models in (with_mnn, with_lightglue):
                    row = pipeline_row(_to_device(models, device), seqs, table, detection, timing, network)
                    rows.append(row | {"device": device_label(device), "num_pairs": len(table)})
                    run.log_metrics({f"{_slug(row)}_{s}": row[s] for s in STAGES})
            timed = set(baselines)
            not_timed = {
                BASELINE_DISPLAY_NAMES[b]: f"no {BASELINE_DISPLAY_NAMES[b]} weights (baselines.weights.{b})"
                for b in params["baselines"]["methods"]
                if b not in timed
            }
            write_inference_table(rows, out, markdown, run.run_id, not_timed)
            run.log_artifact(out)
