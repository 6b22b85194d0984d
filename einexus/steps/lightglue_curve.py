"""RPE AUC@20 of a LightGlue against its training steps: what longer training (the paper preset) buys.

One job trains a LightGlue for the main student of ``lightglue.curve.extractor`` (Ours, ``curve.init``) for
``curve.steps`` steps, as ``lightglue_step`` trains the table's matchers but validating every
``curve.every`` steps, and at step 0 and at each validation it evaluates the matcher by RPE on
``curve.num_pairs`` test pairs, evenly spaced. Both sides' features of those pairs are computed once. MNN
on the same pairs is the reference line. Each point also holds that validation's match precision and
recall on the held-out training pairs, so the figure shows whether the matcher still learns where the test
AUC does not move. The points measured so far are kept beside the checkpoint (``<matcher>.curve.json``), so
a resumed job keeps what the interrupted one measured. The training's MLflow run (stage "matcher") logs
each point as ``test_rpe_auc@20`` at its step, and MNN's as ``test_rpe_auc@20_mnn``.
"""

from __future__ import annotations

import contextlib
import copy
from pathlib import Path
from typing import Annotated

import pandas as pd

from einexus.evaluate import pose
from einexus.evaluate.jobs import OURS, Evaluator, image_size_of, open_rpe
from einexus.evaluate.summary import summarize
from einexus.io import read_curve_points, write_csv, write_curve_points
from einexus.models.lightglue import LightGlueMatcher
from einexus.models.matcher_io import INITS
from einexus.options import LightGlueImages, Opt, StudentFile, TestImageFeatures, TestPairs
from einexus.pairs_file import evenly, pair_pose
from einexus.report.figure_lightglue_steps import plot_curve
from einexus.steps.lightglue import Init, InitFrom, TrainingPairs, lightglue_step

VALIDATION = ("val_precision", "val_recall")
COLUMNS = ["step", "matcher", "rpe_auc@20", *VALIDATION, "num_pairs", "extractor", "student_source", "run_id"]


class CurvePairs:
    """The curve's test pairs with both sides' features, computed once; ``auc(matcher)`` evaluates one."""

    def __init__(self, ev: Evaluator, table: pd.DataFrame, seqs: dict, count_failures: bool):
        self.ev, self.count_failures, self.items = ev, count_failures, []
        for rec in table.to_dict("records"):
            seq = seqs[rec["sequence"]]
            f0, n_events = ev.event_side(seq, float(rec["event_t"]))
            f1 = ev.image_side(rec["sequence"], int(rec["image1_index"]))
            T = pair_pose(rec)
            self.items.append((f0, f1, n_events, T, seq.K))

    def auc(self, matcher) -> float:
        """RPE AUC@20 (percent, as in Table 2) of ``matcher`` on these pairs."""
        rows = [
            pose.evaluate_pair(f0, f1, K, K, T, matcher, self.ev.min_matches, n_events)
            for f0, f1, n_events, T, K in self.items
        ]
        return float(summarize(pd.DataFrame(rows), "rpe", {}, self.count_failures).iloc[0]["rpe_auc@20"])


def lightglue_curve_step(
    params: dict,
    init: Init,
    init_from: InitFrom,
    extractor_file: Path,
    images_file: LightGlueImages,
    events_file: Annotated[Path, Opt("lightglue-events output", flag="--events")],
    student_file: StudentFile,
    train_pairs: TrainingPairs,
    train_sequences: Annotated[list[Path], Opt("rectified training sequences", flag="--sequences")],
    test_image_features: TestImageFeatures,
    test_pairs: TestPairs,
    test_sequences: list[Path],
    infer_dt_ms: int,
    out_matcher: Annotated[Path, Opt("the trained matcher", flag="--out")],
    out_csv: Annotated[Path, Opt(flag="--csv")],
    out_png: Annotated[Path, Opt(flag="--figure")],
    run_id: Path,
) -> None:
    """Train with the curve's schedule, measuring the test AUC@20 along the way (module docstring)."""
    curve = params["lightglue"]["curve"]
    training = copy.deepcopy(params)
    every = int(curve["every"])
    training["lightglue"].update(steps=int(curve["steps"]), val_every=every, checkpoint_every=every)
    points_file = out_matcher.with_name(out_matcher.name + ".curve.json")
    with contextlib.ExitStack() as stack:
        ev, seqs, table = open_rpe(
            stack, params, OURS, extractor_file, test_image_features, student_file, test_pairs,
            test_sequences, infer_dt_ms, None,
        )  # fmt: skip
        test = CurvePairs(
            ev, evenly(table, int(curve["num_pairs"])), seqs, params["evaluation"]["count_failures"]
        )
        size = image_size_of(seqs)
        points = read_curve_points(points_file)
        mnn = test.auc(ev.matcher)

        def on_validate(step: int, model, validation: dict[str, float]) -> dict[str, float]:
            auc = test.auc(LightGlueMatcher(model, INITS[init], size))
            points[step] = {"rpe_auc@20": auc, **{k: validation[k] for k in VALIDATION}}
            write_curve_points(points, points_file)
            return {"test_rpe_auc@20": auc, "test_rpe_auc@20_mnn": mnn}

        lightglue_step(
            training, OURS, init, init_from, extractor_file, images_file, events_file, student_file,
            train_pairs, train_sequences, out_matcher, run_id, on_validate=on_validate,
        )  # fmt: skip
        rows = [{"step": s, "matcher": INITS[init], **v} for s, v in sorted(points.items())]
        rows.append({"step": 0, "matcher": "MNN", "rpe_auc@20": mnn})
        df = pd.DataFrame(rows).assign(
            num_pairs=len(test.items),
            extractor=ev.extractor,
            student_source=ev.info.student_source,
            run_id=run_id.read_text().strip(),
        )[COLUMNS]
        write_csv(df, out_csv)
        plot_curve(df, out_png)
        points_file.unlink(missing_ok=True)
