"""Evaluation stage: similarity and relative pose estimation, one MLflow run (stage "evaluate") per job, on
the shared machinery of ``einexus.evaluate.jobs`` (methods, models, the ``Evaluator``).

Outputs: the per-item CSV (one row per pair or frame, with a ``status``), the one-row summary CSV
(``einexus.evaluate.summary``), and ``run_id``. Image-side features are computed once per extractor by
``image_features_step`` (``einexus.evaluate.image_store``) and read by every job; event-side features once
per job and (sequence, window end).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated, Any

import pandas as pd

from einexus.data.sequence import open_sequences
from einexus.evaluate.image_store import write_image_features
from einexus.evaluate.jobs import (
    METHOD_SLUGS,
    Evaluator,
    dataset_of,
    evaluate_rpe,
    evaluate_similarity,
    open_rpe,
    read_rpe_pairs,
    similarity_frames,
)
from einexus.evaluate.summary import summarize, summary_metrics
from einexus.features import (
    DetectionConfig,
)
from einexus.io import write_csv
from einexus.models.registry import load_image_extractor
from einexus.options import Opt, OptionalStudentFile
from einexus.provenance import provenance
from einexus.tracking import job_run

# the options rpe and similarity share: the method as its file-name slug, and the files it may read
Method = Annotated[str, Opt(choices=METHOD_SLUGS)]
ImageFeatures = Annotated[Path, Opt("the image-features store", flag="--image-features")]
Reconstructed = Annotated[
    Path | None, Opt("E_I on a baseline's reconstructions", flag="--reconstructed-features")
]


def _finish(
    run: Any, ev: Evaluator, task: str, items: pd.DataFrame, params: dict, out: Path, summary: Path
) -> None:
    write_csv(items, out)
    count_failures = bool(params["evaluation"]["count_failures"])
    table = summarize(items, task, ev.describe(task, run.run_id), count_failures)
    write_csv(table, summary)
    run.log_metrics(summary_metrics(table))
    run.log_artifact(out)
    run.log_artifact(summary)


def rpe_step(
    params: dict,
    method: Method,
    extractor_file: Path,
    image_features_file: ImageFeatures,
    student_file: OptionalStudentFile,
    pairs: Path,
    sequences: list[Path],
    infer_dt_ms: int,
    out: Path,
    summary: Path,
    run_id: Path,
    matcher_file: Annotated[Path | None, "a trained LightGlue (else MNN)"] = None,
    reconstructed_file: Reconstructed = None,
) -> None:
    """Relative pose estimation on the pairs (MVSEC-RPE or EC-RPE): per-pair CSV ``out``, one-row ``summary``.

    ``matcher_file``: a trained LightGlue (``matcher_io``) instead of the configured MNN.
    ``reconstructed_file``: a baseline's store of E_I on its reconstructions (``reconstructed_features_step``
    in ``steps.reconstruction``).
    """
    task = "rpe"
    seed = params.get("seed")
    tags = {"rule": f"evaluate_{task}", **provenance(params, seed)}
    with contextlib.ExitStack() as stack:
        ev, seqs, pair_table = open_rpe(
            stack, params, method, extractor_file, image_features_file, student_file, pairs, sequences,
            infer_dt_ms, matcher_file, reconstructed_file,
        )  # fmt: skip
        with job_run("evaluate", ev.run_name(task), ev.run_params(params, task), tags, run_id) as run:
            items = evaluate_rpe(ev, pair_table, seqs)
            _finish(run, ev, task, items, params, Path(out), Path(summary))


def similarity_step(
    params: dict,
    method: Method,
    extractor_file: Path,
    image_features_file: ImageFeatures,
    student_file: OptionalStudentFile,
    sequences: list[Path],
    infer_dt_ms: int,
    out: Path,
    summary: Path,
    run_id: Path,
    reconstructed_file: Reconstructed = None,
) -> None:
    """Event-vs-image similarity on frames of the test sequences: per-frame CSV ``out``, ``summary``."""
    task = "similarity"
    seed = params.get("seed")
    tags = {"rule": f"evaluate_{task}", **provenance(params, seed)}
    with contextlib.ExitStack() as stack:
        seqs = open_sequences(stack, sequences)
        ev = Evaluator.load(
            params, task, method, extractor_file, image_features_file, student_file, infer_dt_ms,
            dataset_of(seqs), reconstructed_file=reconstructed_file,
        )  # fmt: skip
        stack.callback(ev.close)
        frames = similarity_frames(params, seqs)
        with job_run("evaluate", ev.run_name(task), ev.run_params(params, task), tags, run_id) as run:
            items = evaluate_similarity(ev, frames, seqs)
            _finish(run, ev, task, items, params, Path(out), Path(summary))


# ------------------------------------------------------------------------------------------ figure


# ------------------------------------------------------------------------------------ image side


def image_features_step(
    params: dict, extractor_file: Path, pairs: Path, sequences: list[Path], out: Path, run_id: Path
) -> None:
    """E_I's features on every frame that RPE (both pair sides) or the similarity evaluation reads."""
    name, teacher = load_image_extractor(extractor_file)
    detection = DetectionConfig.from_params(params["evaluation"])
    run_params = {"extractor": name, "weights_source": teacher.weights_source, **params}
    tags = {"rule": "image_features", **provenance(params, params.get("seed"))}
    with contextlib.ExitStack() as stack:
        seqs = open_sequences(stack, sequences)
        table = read_rpe_pairs(Path(pairs), seqs)
        frames = similarity_frames(params, seqs)
        for side in ("image0_index", "image1_index"):
            frames += [(s, int(i)) for s, i in zip(table["sequence"], table[side], strict=True)]
        with job_run("evaluate", f"image_features/{name}", run_params, tags, run_id) as run:
            count = write_image_features(Path(out), teacher, seqs, frames, detection, teacher.weights_source)
            run.log_metrics({"num_frames": count})
