"""Validation and test accuracy of the main students against their distillation steps, for both inits.

One job per {extractor, init} (``lfd.student.init``'s ``random`` or ``teacher``) distils the main student
(``lfd.representation``, ``lfd.dt_ms``, ``lfd.losses``) exactly as ``steps.lfd.lfd_step`` does, the same
seed and parameters but that init, so that for the extractor's configured init the curve ends at the
table's student. At step 0 and every ``lfd.curve.every`` steps (and the last) it records the training's own
validation (``train.lfd.validate``: Repeatability@1 and VDA@1 on the held-out frames of the training
sequences) and the test RPE AUC@20 by MNN of the student on ``lfd.curve.num_pairs`` test pairs, evenly
spaced (``evaluate.jobs.evaluate_rpe`` and ``evaluate.summary.summarize``, as the RPE jobs compute it).
Image-Image and Teacher on events are evaluated on the same pairs, once per job: the figure's reference
lines. The points measured so far are kept beside the student (``<student>.curve.json``), so a resumed job
keeps what the interrupted one measured. The training's MLflow run (stage "lfd", rule "lfd_curve") logs
each point at its step: ``curve_val_repeatability@1``, ``curve_val_vda@1`` and ``test_rpe_auc@20``, and
the reference lines at step 0 (``test_rpe_auc@20_image_image``, ``test_rpe_auc@20_teacher_events``).

``figure_lfd_steps_step`` gathers the jobs' CSVs into the figure's CSV and draws it
(``report.figure_lfd_steps``).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
from pathlib import Path
from typing import Annotated

import pandas as pd

from einexus.data.sequence import Sequence
from einexus.errors import EinexusError
from einexus.evaluate.jobs import (
    IMAGE_IMAGE,
    OURS,
    TEACHER_ON_EVENTS,
    Evaluator,
    evaluate_rpe,
    open_rpe,
)
from einexus.evaluate.summary import summarize
from einexus.io import read_curve_points, write_csv, write_curve_points
from einexus.models.student_init import STUDENT_INITS, student_init
from einexus.models.student_io import load_student
from einexus.options import Opt, TestImageFeatures, TestPairs
from einexus.pairs_file import evenly
from einexus.provenance import provenance
from einexus.report.figure_lfd_steps import plot_lfd_steps
from einexus.steps.lfd import lfd_step
from einexus.tracking import job_run

VALIDATION = ("val_repeatability@1", "val_vda@1")
AUC = "rpe_auc@20"
REFERENCES = (IMAGE_IMAGE, TEACHER_ON_EVENTS)
REFERENCE_METRICS = {IMAGE_IMAGE: "image_image", TEACHER_ON_EVENTS: "teacher_events"}  # logged at step 0
COLUMNS = [
    "extractor",
    "init",
    "main",
    "method",
    "step",
    *VALIDATION,
    AUC,
    "num_pairs",
    "student_source",
    "run_id",
]


def subset_auc(ev: Evaluator, pairs: pd.DataFrame, seqs: dict[str, Sequence], count_failures: bool) -> float:
    """RPE AUC@20 (percent, as in the tables) of ``ev``'s method on ``pairs``, as ``rpe_step`` computes it."""
    items = evaluate_rpe(ev, pairs, seqs)
    return float(summarize(items, "rpe", {}, count_failures).iloc[0][AUC])


def lfd_curve_step(
    params: dict,
    init: Annotated[str, Opt(flag="--student-init", choices=STUDENT_INITS)],
    extractor_file: Path,
    cache_file: Annotated[Path, Opt(flag="--cache")],
    sequences: Annotated[list[Path], "rectified training sequences"],
    test_image_features: TestImageFeatures,
    test_pairs: TestPairs,
    test_sequences: list[Path],
    infer_dt_ms: int,
    out_student: Annotated[Path, Opt("the distilled student", flag="--out")],
    out_csv: Annotated[Path, Opt(flag="--csv")],
    run_id: Path,
) -> None:
    """Distil the main student from ``init``, measuring it along the way (module docstring)."""
    if init not in STUDENT_INITS:
        raise EinexusError(f"unknown student init {init!r}; expected one of {', '.join(STUDENT_INITS)}")
    lfd = params["lfd"]
    curve = lfd["curve"]
    training = copy.deepcopy(params)
    training["lfd"]["student"]["init"] = init
    count_failures = bool(params["evaluation"]["count_failures"])
    points_file = out_student.with_name(out_student.name + ".curve.json")
    with contextlib.ExitStack() as stack:
        ev, seqs, table = open_rpe(
            stack, params, TEACHER_ON_EVENTS, extractor_file, test_image_features, None, test_pairs,
            test_sequences, infer_dt_ms, None,
        )  # fmt: skip
        pairs = evenly(table, int(curve["num_pairs"]))
        references = {
            IMAGE_IMAGE: subset_auc(dataclasses.replace(ev, method=IMAGE_IMAGE), pairs, seqs, count_failures),
            TEACHER_ON_EVENTS: subset_auc(ev, pairs, seqs, count_failures),
        }
        points = read_curve_points(points_file)

        def measure(step: int, student, info, validation: dict[str, float]) -> dict[str, float]:
            ours = dataclasses.replace(ev, method=OURS, student=student, info=info)
            auc = subset_auc(ours, pairs, seqs, count_failures)
            points[step] = {**{k: validation.get(k) for k in VALIDATION}, AUC: auc}
            write_curve_points(points, points_file)
            lines = (
                {f"test_{AUC}_{REFERENCE_METRICS[m]}": v for m, v in references.items()} if step == 0 else {}
            )
            return {"test_" + AUC: auc, **lines}

        lfd_step(
            training, extractor_file, cache_file, sequences, lfd["representation"], lfd["dt_ms"],
            lfd["losses"], out_student, run_id, measure=measure, curve_every=int(curve["every"]),
            rule="lfd_curve",
        )  # fmt: skip
        info = load_student(out_student)[1]
        rows = [
            {"method": OURS, "step": s, **v, "student_source": info.student_source}
            for s, v in sorted(points.items())
        ]
        rows += [{"method": m, AUC: references[m]} for m in REFERENCES]  # no student of their own
        df = pd.DataFrame(rows).assign(
            extractor=ev.extractor,
            init=init,
            main=student_init(lfd["student"]["init"], ev.extractor) == init,
            num_pairs=len(pairs),
            run_id=run_id.read_text().strip(),
        )
        df["step"] = df["step"].astype("Int64")  # none for the reference lines
        write_csv(df.reindex(columns=COLUMNS), out_csv)
        points_file.unlink(missing_ok=True)


def gather_curves(curves: list[pd.DataFrame]) -> pd.DataFrame:
    """The figure's rows: every job's Ours points, and each extractor's reference lines once (every job of
    an extractor evaluates them on the same pairs; the first job's are kept, without an init)."""
    if not curves:
        raise EinexusError("figure-lfd-steps: no curve to draw")
    df = pd.concat(curves, ignore_index=True).reindex(columns=COLUMNS)
    ours = df[df["method"] == OURS]
    refs = df[df["method"] != OURS].drop_duplicates(["extractor", "method"]).assign(init=pd.NA, main=pd.NA)
    out = pd.concat([ours, refs], ignore_index=True)
    out["step"] = out["step"].astype("Int64")
    return out


def figure_lfd_steps_step(
    params: dict,
    curves: Annotated[list[Path], "lfd-curve CSVs"],
    out_csv: Annotated[Path, Opt(flag="--out")],
    out_png: Annotated[Path, Opt(flag="--figure")],
    run_id: Path,
) -> None:
    """``results/figure_lfd_steps.{csv,png}`` from the per-{extractor, init} curve CSVs."""
    prov = provenance(params, params.get("seed"))
    tags = {"rule": "figure_lfd_steps", **prov}
    with job_run("tables", "figure_lfd_steps", params, tags, run_id) as run:
        df = gather_curves([pd.read_csv(path, keep_default_na=True) for path in curves])
        write_csv(df, out_csv)
        plot_lfd_steps(df, out_png)
        curves_drawn = df.loc[df["method"] == OURS, ["extractor", "init"]].drop_duplicates()
        run.log_metrics({"num_rows": len(df), "num_curves": len(curves_drawn)})
        run.log_artifact(out_csv)
        run.log_artifact(out_png)
