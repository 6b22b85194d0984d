"""Fig. 5: matches drawn on the first RPE pairs, as the RPE job of that method and matcher matches them.

A module of its own, beside ``steps.evaluate``, so that the evaluation jobs (most of the DAG) do not import
matplotlib for a figure that one job draws.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

import numpy as np

from einexus.evaluate.jobs import open_rpe
from einexus.gt_matches import ground_truth_matches
from einexus.names import EXTRACTOR_DISPLAY_NAMES, METHOD_SLUGS
from einexus.options import Opt, OptionalStudentFile
from einexus.pairs_file import pair_pose
from einexus.report.figure_matches import MatchPanel, match_labels, plot_matches
from einexus.report.figure_pairs import event_image


def figure_matches_step(
    params: dict,
    method: Annotated[str, Opt(choices=METHOD_SLUGS)],
    extractor_file: Path,
    image_features_file: Annotated[Path, Opt(flag="--image-features")],
    student_file: OptionalStudentFile,
    matcher_file: Annotated[Path | None, "a trained LightGlue (else MNN)"],
    pairs: Path,
    sequences: list[Path],
    infer_dt_ms: int,
    out: Path,
) -> None:
    """``report.figure_matches`` on the first ``benchmark.figure_pairs`` RPE pairs, as the RPE job matches."""
    with contextlib.ExitStack() as stack:
        ev, seqs, table = open_rpe(
            stack, params, method, extractor_file, image_features_file, student_file, pairs, sequences,
            infer_dt_ms, matcher_file,
        )  # fmt: skip
        table = table.head(int(params["benchmark"]["figure_pairs"]))
        panels = []
        for rec in table.to_dict("records"):
            s, seq = rec["sequence"], seqs[rec["sequence"]]
            f1 = ev.image_side(s, int(rec["image1_index"]))
            if ev.event_based:
                f0, _ = ev.event_side(seq, float(rec["event_t"]))
                left = event_image(seq, float(rec["event_t"]), infer_dt_ms / 1000.0)
            else:
                f0 = ev.image_side(s, int(rec["image0_index"]))
                left = np.repeat(seq.image(int(rec["image0_index"]))[..., None] / 255.0, 3, axis=2)
            matches = ev.matcher.match(f0, f1) if len(f0) and len(f1) else np.zeros((0, 2), np.int64)
            T = pair_pose(rec)
            gt = ground_truth_matches(
                f0.pixels, f1.pixels, seq.depth(int(rec["view0"])), seq.depth(int(rec["view1"])), seq.K, T
            )
            panels.append(
                MatchPanel(
                    title=f"{s} views {rec['view0']} -> {rec['view1']}",
                    left=left,
                    right=np.repeat(seq.image(int(rec["image1_index"]))[..., None] / 255.0, 3, axis=2),
                    pixels0=f0.pixels[matches[:, 0]],
                    pixels1=f1.pixels[matches[:, 1]],
                    labels=match_labels(matches, gt.matches0),
                )
            )
        name = EXTRACTOR_DISPLAY_NAMES[ev.extractor]
        plot_matches(panels, f"{name} {ev.method} {ev.matcher.name}", Path(out))
