"""What every evaluation job shares: the methods, the models a job loads (``JobModels``), the features it
computes once (``FeatureCache``), the ``Evaluator`` that turns one pair or frame into a result row, and the
readers of the pairs and frames. The evaluation steps (``einexus.steps.evaluate``) and the other steps that
evaluate (the curves, the rig, inference time, NMS/top-k) build on it.

A job evaluates one method with one image extractor E_I at one inference window ``infer_dt_ms``:

* ``"Ours"``: the distilled event extractor E_E on its event representation of ``[t - dt, t]``;
* ``"Teacher on events"``: the frozen E_I on the event-count image of the same window;
* ``"Image-Image"`` (RPE only): E_I on the frame at the event time;
* a reconstruction baseline (``"E2VID+"``, ``"HyperE2VID"``, ``"FireNet"``): E_I on the frame that the
  network reconstructed from the events at that time (``einexus.steps.reconstruction``), matched by the
  image-image pipeline (MNN, or the Image-Image LightGlue).

The dataset (``mvsec`` or ``ec``) is the test sequences' own (``Sequence.dataset``): EC's jobs are these
same steps on EC's sequences, with EC's settings in ``params`` (``einexus.config.ec_view``).

Side 1 is always E_I on the other frame. Ours and Teacher on events restrict detection to the 3x3-dilated
event mask; a reconstruction is a whole frame, so a baseline detects anywhere, as on a frame.
"""

from __future__ import annotations

import contextlib
import os
from collections import Counter
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from einexus import names
from einexus.data.sequence import Sequence, open_sequences
from einexus.errors import DataError, EinexusError
from einexus.evaluate import pose, similarity
from einexus.evaluate.image_store import ImageFeatureStore
from einexus.event_input import event_window
from einexus.features import (
    DetectionConfig,
    Features,
    MatcherConfig,
    student_input,
    student_window_features,
    teacher_event_features,
)
from einexus.models.lightglue import LightGlueMatcher
from einexus.models.matcher_io import MatcherInfo, load_matcher
from einexus.models.registry import load_image_extractor
from einexus.models.student_io import StudentInfo, load_student
from einexus.names import BASELINE_DISPLAY_NAMES, IMAGE_IMAGE, OURS, TEACHER_ON_EVENTS
from einexus.pairs_file import POSE_COLUMNS, evenly_spaced, pair_pose, read_pairs

METHODS = (IMAGE_IMAGE, OURS, TEACHER_ON_EVENTS)
BASELINES = tuple(BASELINE_DISPLAY_NAMES.values())
METHOD_SLUGS = {**names.METHOD_SLUGS, **BASELINE_DISPLAY_NAMES}  # file names, in the command line's order
TASK_METHODS = {"rpe": METHODS + BASELINES, "similarity": (OURS, TEACHER_ON_EVENTS, *BASELINES)}
COUNT_IMAGE = "count_image"  # the representation column of "Teacher on events"
PAIR_COLUMNS = ["sequence", "view0", "view1", "event_t", "image_t", "image0_index", "image1_index"]
FRAME_COLUMNS = ["sequence", "image_index", "image_t"]


def tqdm_mininterval() -> float:
    """Seconds between progress updates: ``TQDM_MININTERVAL`` or 10 (keeps Snakemake logs short)."""
    try:
        return float(os.environ.get("TQDM_MININTERVAL", "10"))
    except ValueError:
        return 10.0


class FeatureCache:
    """Values computed on first request and dropped after their last announced use."""

    def __init__(self, uses: Counter):
        self._left = Counter(uses)
        self._store: dict[Hashable, Any] = {}

    def get(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        value = self._store[key] if key in self._store else compute()
        self._left[key] -= 1
        if self._left[key] > 0:
            self._store[key] = value
        else:
            self._store.pop(key, None)
        return value

    def __len__(self) -> int:
        return len(self._store)


@dataclass(frozen=True)
class JobModels:
    """The models one evaluation job runs, checked against each other: E_I, the student of Ours (if any)
    and the matcher (MNN, or a LightGlue trained on exactly these features)."""

    extractor: str
    teacher: Any
    student: Any | None
    info: StudentInfo | None
    matcher: MatcherConfig | LightGlueMatcher
    matcher_info: MatcherInfo | None

    @classmethod
    def load(
        cls,
        evaluation: dict,
        task: str,
        method: str,
        extractor_file: Path,
        student_file: Path | None,
        matcher_file: Path | None = None,
        image_size: tuple[int, int] = (0, 0),
        image_size1: tuple[int, int] | None = None,
    ) -> JobModels:
        """``image_size``: (width, height) of both sides for LightGlue, or of side 0 with ``image_size1``."""
        if method not in TASK_METHODS[task]:
            raise EinexusError(
                f"evaluate {task}: unknown method {method!r}; expected one of {', '.join(TASK_METHODS[task])}"
            )
        if (method == OURS) != (student_file is not None):
            need = "needs a student file" if method == OURS else "takes no student file"
            raise EinexusError(f"evaluate {task}: method {method!r} {need}")
        name, teacher = load_image_extractor(extractor_file)
        student, info = None, None
        if student_file is not None:
            student, info = load_student(student_file)
            if info.extractor != name:
                raise DataError(
                    student_file, f"student of {info.extractor!r}, but the image extractor is {name!r}"
                )
            if info.teacher_source != teacher.weights_source:
                raise DataError(
                    student_file,
                    f"distilled from teacher weights {info.teacher_source!r}, but {extractor_file} holds "
                    f"{teacher.weights_source!r}",
                )
        matcher, matcher_info = MatcherConfig.from_params(evaluation), None
        if matcher_file is not None:
            sizes = (image_size, image_size1)
            matcher, matcher_info = _lightglue(matcher_file, task, method, name, teacher, info, sizes)
        return cls(name, teacher, student, info, matcher, matcher_info)


@dataclass
class Evaluator:
    """The models of one job and how each side's features are made."""

    method: str
    extractor: str
    teacher: Any
    images: ImageFeatureStore
    student: Any | None
    info: StudentInfo | None
    detection: DetectionConfig
    matcher: MatcherConfig | LightGlueMatcher
    matcher_info: MatcherInfo | None
    min_matches: int
    infer_dt_ms: int | None
    dataset: str
    reconstructed: ImageFeatureStore | None = None  # a baseline's side 0: E_I on the reconstructions

    @classmethod
    def load(
        cls,
        params: dict,
        task: str,
        method: str,
        extractor_file: Path,
        image_features_file: Path,
        student_file: Path | None,
        infer_dt_ms: int,
        dataset: str,
        matcher_file: Path | None = None,
        image_size: tuple[int, int] = (0, 0),
        reconstructed_file: Path | None = None,
    ) -> Evaluator:
        evaluation = params["evaluation"]
        models = JobModels.load(
            evaluation, task, method, extractor_file, student_file, matcher_file, image_size
        )
        if (method in BASELINES) != (reconstructed_file is not None):
            need = "needs" if method in BASELINES else "takes no"
            need += " reconstructed features"
            raise EinexusError(f"evaluate {task}: method {method!r} {need}")
        dt = int(infer_dt_ms) if method in (OURS, TEACHER_ON_EVENTS) else None  # a window: only these
        if dt is not None and dt <= 0:
            raise EinexusError(f"evaluate {task}: infer_dt_ms must be positive, got {infer_dt_ms}")
        detection = DetectionConfig.from_params(evaluation)
        source = models.teacher.weights_source
        reconstructed = None
        if reconstructed_file is not None:
            reconstructed = ImageFeatureStore.open(reconstructed_file, source, detection, method)
        return cls(
            method=method,
            extractor=models.extractor,
            teacher=models.teacher,
            images=ImageFeatureStore.open(image_features_file, source, detection),
            student=models.student,
            info=models.info,
            detection=detection,
            matcher=models.matcher,
            matcher_info=models.matcher_info,
            min_matches=int(evaluation.get("min_matches", 5)),
            infer_dt_ms=dt,
            dataset=dataset,
            reconstructed=reconstructed,
        )

    @property
    def event_based(self) -> bool:
        """Side 0 comes from the event window (Ours, Teacher on events), not from a stored frame."""
        return self.method in (OURS, TEACHER_ON_EVENTS)

    def image_side(self, sequence: str, index: int) -> Features:
        return self.images.get(sequence, index)

    def frame_side(self, sequence: str, index: int) -> Features:
        """Side 0 of a frame-based method: the frame itself, or a baseline's reconstruction of it."""
        store = self.reconstructed if self.reconstructed is not None else self.images
        return store.get(sequence, index)

    def close(self) -> None:
        self.images.close()
        if self.reconstructed is not None:
            self.reconstructed.close()

    def event_side(self, seq: Sequence, t_end: float) -> tuple[Features, int]:
        """Features of the events in ``[t_end - infer_dt, t_end)`` and their number.

        The student reads the window exactly as LFD training reads it (``einexus.event_input``).
        """
        assert self.infer_dt_ms is not None
        if self.method == OURS:
            assert self.student is not None and self.info is not None
            event_input = student_input(self.info, self.infer_dt_ms, self.detection)
            return student_window_features(self.student, event_input, seq, t_end, self.detection)
        events = seq.events_between(*event_window(t_end, self.infer_dt_ms))
        return teacher_event_features(self.teacher, events, seq.height, seq.width, self.detection), len(
            events
        )

    def describe(self, task: str, run_id: str | None = None) -> dict[str, str]:
        """The descriptive summary columns; empty where not applicable."""
        info = self.info
        meta = {
            "dataset": self.dataset,
            "task": task,
            "extractor": self.extractor,
            "method": self.method,
            "matcher": self.matcher.name,
            "representation": "",
            "train_dt_ms": "",
            "infer_dt_ms": "" if self.infer_dt_ms is None else str(self.infer_dt_ms),
            "losses": "",
            "teacher_source": self.teacher.weights_source,
            "student_source": "",
            "matcher_source": "",
            "run_id": run_id or "",
        }
        if self.method == TEACHER_ON_EVENTS:
            meta["representation"] = COUNT_IMAGE
        if self.reconstructed is not None:  # the event side's network: here the reconstruction's
            meta["student_source"] = self.reconstructed.reconstruction_source
        if self.matcher_info is not None:
            meta["matcher_source"] = self.matcher_info.description
        if info is not None:
            meta.update(
                representation=info.representation,
                train_dt_ms=str(info.dt_ms),
                losses="+".join(info.losses),
                student_source=info.student_source,
            )
        return meta

    def run_params(self, params: dict, task: str) -> dict:
        """MLflow params of the job ("none" for what does not apply)."""
        meta = self.describe(task)
        return {
            "dataset": self.dataset,
            "task": task,
            "extractor": self.extractor,
            "method": self.method,
            "matcher": self.matcher.name,
            "representation": meta["representation"] or "none",
            "dt_ms": meta["train_dt_ms"] or "none",
            "infer_dt_ms": meta["infer_dt_ms"] or "none",
            "num_bins": "none" if self.info is None else str(self.info.num_bins),
            "losses": meta["losses"] or "none",
            "weights_source": meta["teacher_source"],
            "student_source": meta["student_source"] or "none",
            "matcher_source": meta["matcher_source"] or "none",
            "seed": params.get("seed"),
            "evaluation": params["evaluation"],
        }

    def run_name(self, task: str) -> str:
        parts = [self.dataset, task, self.extractor, self.method.lower().replace(" ", "_").replace("-", "_")]
        if self.info is not None:
            parts.append(f"{self.info.representation}_dt{self.info.dt_ms}_{'+'.join(self.info.losses)}")
        if self.infer_dt_ms is not None:
            parts.append(f"infer{self.infer_dt_ms}")
        return "_".join(parts)


def _lightglue(
    path: Path,
    task: str,
    method: str,
    extractor: str,
    teacher: Any,
    student: StudentInfo | None,
    sizes: tuple[tuple[int, int], tuple[int, int] | None],
) -> tuple[LightGlueMatcher, MatcherInfo]:
    """A trained LightGlue for this job, refused if it was trained on other features."""
    if task != "rpe" or method == TEACHER_ON_EVENTS:
        raise EinexusError(f"evaluate {task}: LightGlue matches Image-Image and Ours in RPE, not {method!r}")
    model, info = load_matcher(path)
    trained_on = IMAGE_IMAGE if method in BASELINES else method  # a baseline matches frame to frame
    expected = (extractor, trained_on, teacher.weights_source, student.student_source if student else "")
    found = (info.extractor, info.method, info.teacher_source, info.student_source)
    if found != expected:
        raise DataError(path, f"trained on {found}, but this job evaluates {expected}")
    return LightGlueMatcher(model, info.label, *sizes), info


def progress_bar(total: int, desc: str) -> tqdm:
    """A tqdm bar updated every ``tqdm_mininterval`` seconds."""
    return tqdm(total=total, desc=desc, mininterval=tqdm_mininterval())


# ---------------------------------------------------------------------------------------------- RPE


def read_rpe_pairs(path: Path, seqs: dict[str, Sequence]) -> pd.DataFrame:
    """The pairs file, checked against the open sequences (one-line DataError naming the file)."""
    df = read_pairs(path)
    missing = [c for c in PAIR_COLUMNS + POSE_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(path, f"missing column '{missing[0]}'")
    unknown = sorted(set(df["sequence"].astype(str)) - set(seqs))
    if unknown:
        known = ", ".join(sorted(seqs)) or "none"
        raise DataError(path, f"sequence {unknown[0]!r} is not among the test sequence files ({known})")
    df = df.copy()
    df["sequence"] = df["sequence"].astype(str)
    for name in ("image0_index", "image1_index"):
        for s, idx in zip(df["sequence"], df[name], strict=True):
            if not 0 <= int(idx) < len(seqs[s].image_t):
                raise DataError(path, f"{name} {int(idx)} is out of range for sequence {s!r}")
    return df


def evaluate_rpe(ev: Evaluator, pairs: pd.DataFrame, seqs: dict[str, Sequence]) -> pd.DataFrame:
    """One row per pair: the pair's identity columns and ``pose.METRIC_COLUMNS``."""
    event_keys = [(s, float(t)) for s, t in zip(pairs["sequence"], pairs["event_t"], strict=True)]
    events = FeatureCache(Counter(event_keys) if ev.event_based else Counter())
    rows = []
    with progress_bar(len(pairs), f"rpe {ev.extractor} {ev.method}") as bar:
        for rec in pairs.to_dict("records"):
            s = rec["sequence"]
            seq = seqs[s]
            f1 = ev.image_side(s, int(rec["image1_index"]))
            if ev.event_based:
                t = float(rec["event_t"])
                f0, n_events = events.get((s, t), lambda seq=seq, t=t: ev.event_side(seq, t))
            else:
                f0, n_events = ev.frame_side(s, int(rec["image0_index"])), None
            T = pair_pose(rec)
            metrics = pose.evaluate_pair(
                f0, f1, seq.K, seq.K, T, ev.matcher, ev.min_matches, num_events=n_events
            )
            rows.append({c: rec[c] for c in PAIR_COLUMNS} | metrics)
            bar.update()
    return pd.DataFrame(rows, columns=PAIR_COLUMNS + pose.METRIC_COLUMNS)


def image_size_of(seqs: dict[str, Sequence]) -> tuple[int, int]:
    """``(width, height)`` shared by all sequences, as LightGlue normalises keypoints by it."""
    sizes = {(seq.width, seq.height) for seq in seqs.values()}
    if len(sizes) != 1:
        raise EinexusError(f"the test sequences differ in size ({sorted(sizes)}); LightGlue needs one")
    return sizes.pop()


def dataset_of(seqs: dict[str, Sequence]) -> str:
    """The one dataset of the test sequences: a job's rows belong to one benchmark's tables."""
    datasets = {seq.dataset for seq in seqs.values()}
    if len(datasets) != 1:
        raise EinexusError(f"the test sequences come from several datasets ({sorted(datasets)}), not one")
    return datasets.pop()


def open_rpe(
    stack: contextlib.ExitStack,
    params: dict,
    method: str,
    extractor_file: Path,
    image_features_file: Path,
    student_file: Path | None,
    pairs: Path,
    sequences: list[Path],
    infer_dt_ms: int,
    matcher_file: Path | None,
    reconstructed_file: Path | None = None,
) -> tuple[Evaluator, dict[str, Sequence], pd.DataFrame]:
    """The sequences, the RPE evaluator (its stores closed with ``stack``) and the checked pairs table."""
    seqs = open_sequences(stack, sequences)
    size = image_size_of(seqs) if matcher_file is not None else (0, 0)
    ev = Evaluator.load(
        params,
        "rpe",
        method,
        extractor_file,
        image_features_file,
        student_file,
        infer_dt_ms,
        dataset_of(seqs),
        matcher_file,
        size,
        reconstructed_file,
    )
    stack.callback(ev.close)
    return ev, seqs, read_rpe_pairs(Path(pairs), seqs)


# ---------------------------------------------------------------------------------------- similarity


def select_frames(seqs: dict[str, Sequence], num_frames: int, max_dt_s: float) -> list[tuple[str, int]]:
    """``num_frames`` frames spread evenly over the pooled frames of the sequences (in the given order)
    whose window ``[t - max_dt_s, t]`` lies after the first event; all of them if there are fewer.

    Deterministic and independent of the job's own ``infer_dt_ms``: every window length sees the same
    frames.
    """
    pool = [
        (name, int(i))
        for name, seq in seqs.items()
        for i in np.flatnonzero(seq.image_t - max_dt_s >= seq.first_event_t)
    ]
    if num_frames <= 0:
        return []
    return [pool[k] for k in evenly_spaced(len(pool), num_frames)]


def similarity_frames(params: dict, seqs: dict[str, Sequence]) -> list[tuple[str, int]]:
    """The frames of the similarity evaluation (``select_frames`` with the config's count and window)."""
    cfg = params["evaluation"]["similarity"]
    max_dt_ms = max(int(d) for d in cfg["infer_dt_ms"])
    frames = select_frames(seqs, int(cfg["num_frames"]), max_dt_ms / 1000.0)
    if not frames:
        raise EinexusError(
            f"evaluate similarity: no frame of {', '.join(seqs) or 'the test sequences'} has "
            f"{max_dt_ms} ms of events before it"
        )
    return frames


def evaluate_similarity(
    ev: Evaluator, frames: list[tuple[str, int]], seqs: dict[str, Sequence]
) -> pd.DataFrame:
    """One row per frame: ``sequence, image_index, image_t`` and ``similarity.METRIC_COLUMNS``."""
    rows = []
    with progress_bar(len(frames), f"similarity {ev.extractor} {ev.method}") as bar:
        for name, index in frames:
            seq = seqs[name]
            t = float(seq.image_t[index])
            f0, n_events = ev.event_side(seq, t) if ev.event_based else (ev.frame_side(name, index), None)
            f1 = ev.image_side(name, index) if n_events != 0 else Features.empty(f0.descriptor_dim)
            metrics = similarity.evaluate_frame(
                f0, f1, seq.width, seq.height, ev.matcher, ev.min_matches, num_events=n_events
            )
            rows.append({"sequence": name, "image_index": index, "image_t": t} | metrics)
            bar.update()
    return pd.DataFrame(rows, columns=FRAME_COLUMNS + similarity.METRIC_COLUMNS)
