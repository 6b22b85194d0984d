"""The supplement's detection sweep: NMS radius x top-k against Repeatability@1 and RPE AUC@20.

One extractor's main student (Ours) is evaluated at every ``(nms_radius, top_k)`` of
``evaluation.nms_topk``: Repeatability@1 on the similarity frames, RPE AUC@20 on the MVSEC-RPE pairs, by
MNN and by Ours' LightGlue. ``num_frames`` frames and ``num_pairs`` pairs, evenly spaced, keep it
affordable on a CPU (the figure says how many). Each model runs once per frame and window; only detection
and matching repeat per setting. The image side is detected here too, since the image-feature store holds
one setting only. The values are fractions, as the paper plots them. One MLflow run (stage "evaluate")
records every value, and the CSV names the weights and that run.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

import numpy as np
import pandas as pd

from einexus.data.sequence import EventWindow, Sequence, open_sequences
from einexus.evaluate import pose, similarity
from einexus.evaluate.jobs import (
    OURS,
    PAIR_COLUMNS,
    JobModels,
    image_size_of,
    progress_bar,
    read_rpe_pairs,
    select_frames,
)
from einexus.evaluate.summary import summarize
from einexus.event_input import EventInput
from einexus.features import (
    DetectionConfig,
    Features,
    MatcherConfig,
    extract_features,
    image_outputs,
    masked_features,
    student_event_outputs,
    student_input,
)
from einexus.io import write_csv
from einexus.options import Opt, StudentFile
from einexus.pairs_file import evenly, pair_pose
from einexus.provenance import provenance
from einexus.report.figure_nms_topk import plot_nms_topk
from einexus.report.reference import load_reference
from einexus.tracking import job_run

COLUMNS = [
    "metric", "nms_radius", "top_k", "value", "paper", "num_items", "num_ok", "extractor",
    "teacher_source", "student_source", "matcher_source", "run_id",
]  # fmt: skip


def sweep_settings(evaluation: dict) -> list[DetectionConfig]:
    """Every ``(nms_radius, top_k)`` of ``evaluation.nms_topk``, with the evaluation's border and mask."""
    base = DetectionConfig.from_params(evaluation)
    sweep = evaluation["nms_topk"]
    return [
        DetectionConfig(
            k=int(k), border=base.border, nms_radius=int(r), event_mask_quirk=base.event_mask_quirk
        )
        for r in sweep["nms_radii"]
        for k in sweep["top_k"]
    ]


class Sweep:
    """Features of one frame and one window at every setting, from one forward pass of each model."""

    def __init__(self, models: JobModels, settings: list[DetectionConfig], event_input: EventInput):
        self.models, self.settings, self.event_input = models, settings, event_input

    def image(self, seq: Sequence, index: int) -> list[Features]:
        """E_I's features on frame ``index``, one per setting."""
        out = image_outputs(self.models.teacher, seq.image(index))
        stride = int(self.models.teacher.stride)
        return [extract_features(out, stride, c.k, c.border, c.nms_radius) for c in self.settings]

    def events(self, seq: Sequence, t_end: float) -> tuple[list[Features], EventWindow]:
        """The student's features on the window ending at ``t_end``, one per setting, and the window."""
        student, event_input = self.models.student, self.event_input
        window = event_input.window(t_end)
        events = seq.events_between(*window)
        if len(events) == 0:
            return [Features.empty(int(student.descriptor_dim))] * len(self.settings), events
        out = student_event_outputs(student, event_input, events, window, seq.height, seq.width)
        mask = event_input.mask(events, seq.height, seq.width)
        return [masked_features(student, out, mask, c) for c in self.settings], events


def _similarity_rows(
    sweep: Sweep,
    frames: list[tuple[str, int]],
    seqs: dict[str, Sequence],
    mnn: MatcherConfig,
    min_matches: int,
) -> list[list[dict]]:
    rows: list[list[dict]] = [[] for _ in sweep.settings]
    with progress_bar(len(frames), "nms/top-k similarity") as bar:
        for name, index in frames:
            seq = seqs[name]
            event_side, events = sweep.events(seq, float(seq.image_t[index]))
            for row, f0, f1 in zip(rows, event_side, sweep.image(seq, index), strict=True):
                metrics = similarity.evaluate_frame(
                    f0, f1, seq.width, seq.height, mnn, min_matches, num_events=len(events)
                )
                row.append(metrics)
            bar.update()
    return rows


def _rpe_rows(
    sweep: Sweep, pairs: pd.DataFrame, seqs: dict[str, Sequence], matchers: list, min_matches: int
) -> list[list[list[dict]]]:
    """``rows[matcher][setting]``: one pose row per pair."""
    rows: list[list[list[dict]]] = [[[] for _ in sweep.settings] for _ in matchers]
    with progress_bar(len(pairs), "nms/top-k rpe") as bar:
        for rec in pairs.to_dict("records"):
            seq = seqs[rec["sequence"]]
            event_side, events = sweep.events(seq, float(rec["event_t"]))
            image_side = sweep.image(seq, int(rec["image1_index"]))
            T = pair_pose(rec)
            for by_setting, matcher in zip(rows, matchers, strict=True):
                for row, f0, f1 in zip(by_setting, event_side, image_side, strict=True):
                    row.append(
                        {c: rec[c] for c in PAIR_COLUMNS}
                        | pose.evaluate_pair(f0, f1, seq.K, seq.K, T, matcher, min_matches, len(events))
                    )
            bar.update()
    return rows


def _paper_value(reference: pd.DataFrame, metric: str, setting: DetectionConfig) -> float:
    hit = reference[
        (reference["metric"] == metric)
        & (reference["nms_radius"] == setting.nms_radius)
        & (reference["top_k"] == setting.k)
    ]
    return float(hit["value"].iloc[0]) if len(hit) else float("nan")


def figure_nms_topk_step(
    params: dict,
    extractor_file: Path,
    student_file: StudentFile,
    matcher_file: Annotated[Path, "the student's trained LightGlue"],
    pairs: Path,
    sequences: list[Path],
    infer_dt_ms: int,
    out_csv: Annotated[Path, Opt(flag="--out")],
    out_png: Annotated[Path, Opt(flag="--figure")],
    run_id: Path,
) -> None:
    """The sweep's CSV (one row per metric and setting), its three-panel PNG and its MLflow run."""
    evaluation = params["evaluation"]
    cfg = evaluation["nms_topk"]
    settings = sweep_settings(evaluation)
    count_failures = bool(evaluation["count_failures"])
    min_matches = int(evaluation["min_matches"])
    with contextlib.ExitStack() as stack:
        seqs = open_sequences(stack, sequences)
        models = JobModels.load(
            evaluation, "rpe", OURS, extractor_file, student_file, matcher_file, image_size_of(seqs)
        )
        mnn = MatcherConfig.from_params(evaluation)
        event_input = student_input(models.info, infer_dt_ms, DetectionConfig.from_params(evaluation))
        sweep = Sweep(models, settings, event_input)
        frames = select_frames(seqs, int(cfg["num_frames"]), infer_dt_ms / 1000.0)
        table = evenly(read_rpe_pairs(Path(pairs), seqs), int(cfg["num_pairs"]))
        run_params = {
            "extractor": models.extractor,
            "weights_source": models.teacher.weights_source,
            "student_source": models.info.student_source,
            "matcher_source": models.matcher_info.matcher_source,
            "infer_dt_ms": infer_dt_ms,
            "num_pairs": len(table),
            "num_frames": len(frames),
            "evaluation": evaluation,
        }
        tags = {
            "rule": "figure_nms_topk",
            "extractor": models.extractor,
            **provenance(params, params.get("seed")),
        }
        with job_run("evaluate", f"nms_topk_{models.extractor}", run_params, tags, run_id) as run:
            similarity_rows = _similarity_rows(sweep, frames, seqs, mnn, min_matches)
            rpe_rows = _rpe_rows(sweep, table, seqs, [mnn, models.matcher], min_matches)
            reference = load_reference("nms_topk")
            records = []
            results = [("repeatability@1", "similarity", similarity_rows, "repeatability@1", 1.0)]
            results += [
                (f"rpe_auc@20_{name}", "rpe", by_setting, "rpe_auc@20", 0.01)  # summaries hold percent
                for name, by_setting in zip(("mnn", "lg"), rpe_rows, strict=True)
            ]
            for metric, task, by_setting, column, scale in results:
                for setting, rows in zip(settings, by_setting, strict=True):
                    summary = summarize(pd.DataFrame(rows), task, {}, count_failures).iloc[0]
                    records.append(
                        {
                            "metric": metric,
                            "nms_radius": setting.nms_radius,
                            "top_k": setting.k,
                            "value": float(summary[column]) * scale,
                            "paper": _paper_value(reference, metric, setting),
                            "num_items": int(summary["num_items"]),
                            "num_ok": int(summary["num_ok"]),
                        }
                    )
            df = pd.DataFrame(records).assign(
                extractor=models.extractor,
                teacher_source=models.teacher.weights_source,
                student_source=models.info.student_source,
                matcher_source=models.matcher_info.matcher_source,
                run_id=run.run_id,
            )[COLUMNS]
            run.log_metrics(
                {
                    f"{r.metric}/nms{r.nms_radius}_k{r.top_k}": r.value
                    for r in df.itertuples()
                    if np.isfinite(r.value)
                }
            )
            write_csv(df, out_csv)
            plot_nms_topk(df, out_png)
            run.log_artifact(out_csv)
            run.log_artifact(out_png)
