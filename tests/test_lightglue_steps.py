"""The LightGlue stage end to end on tiny sequences: training features, f.s. and f.t., RPE with it."""

from __future__ import annotations

import math
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest
import torch
from tiny_sequences import save_tiny_models, write_tiny_pairs, write_tiny_sequence

from einexus import tracking
from einexus.errors import DataError, EinexusError
from einexus.gt_matches import IGNORE, UNMATCHED
from einexus.models.lightglue import load_official_lightglue, new_lightglue
from einexus.models.matcher_io import load_matcher
from einexus.report.figure_matches import match_labels
from einexus.steps import evaluate as evaluate_steps
from einexus.steps import lightglue as steps
from einexus.steps.figure_matches import figure_matches_step
from einexus.steps.lightglue_curve import lightglue_curve_step
from einexus.steps.nms_topk import figure_nms_topk_step

torch.set_num_threads(1)


def params() -> dict:
    return {
        "seed": 0,
        "einexus_version": "test",
        "lfd": {"dt_ms": 100},
        "lightglue": {
            "k": 16,
            "num_pairs": 6,
            "val_pairs": 2,
            "frame_stride": 1,
            "steps": 2,
            "batch": 2,
            "lr": 1e-4,
            "checkpoint_every": 1,
            "val_every": 1,
        },
        "evaluation": {
            "k": 32,
            "border": 4,
            "nms_radius": 2,
            "matcher": {"dual_softmax": True, "temperature": 0.1, "threshold": 0.0},
            "min_matches": 5,
            "count_failures": False,
            "event_mask_quirk": False,
            "similarity": {"num_frames": 2, "infer_dt_ms": [100]},
        },
    }


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("lightglue")
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
        mp.chdir(root)
        tracking.init_tracking(root / "artifacts", stages=("matcher", "evaluate"))
        save_tiny_models(root, 3)
        seqs = [write_tiny_sequence(root / f"seq_{k}.h5", f"seq_{k}", s) for s, k in enumerate("ab")]
        pairs = write_tiny_pairs(root / "pairs.csv", seqs, [(3, 5), (4, 6), (5, 8), (6, 9), (7, 10), (8, 11)])
        p = params()
        steps.lightglue_images_step(p, root / "superpoint.pt", pairs, seqs, root / "images.h5", root / "i.id")
        steps.lightglue_events_step(p, root / "student.pt", pairs, seqs, root / "events.h5", root / "e.id")
        yield {"root": root, "seqs": seqs, "pairs": pairs}
    mlflow.set_tracking_uri(previous)


def train(setup, method: str, init: str, init_from: str | None, out: str) -> Path:
    root = setup["root"]
    ours = method == "Ours"
    steps.lightglue_step(
        params(),
        method,
        init,
        init_from,
        root / "superpoint.pt",
        root / "images.h5",
        root / "events.h5" if ours else None,
        root / "student.pt" if ours else None,
        setup["pairs"],
        setup["seqs"],
        root / out,
        root / f"{out}.id",
    )
    return root / out


def test_scratch_then_finetune_and_rpe_with_the_trained_matcher(setup):
    root = setup["root"]
    scratch = train(setup, "Image-Image", "scratch", None, "ii_scratch.pt")
    model, info = load_matcher(scratch)
    assert (info.method, info.init, info.init_source, info.label) == (
        "Image-Image",
        "scratch",
        "random",
        "LG (f.s.)",
    )
    assert info.matcher_source == "trained:einexus LightGlue, 2 steps, 16 kpts, seed 0"
    assert not Path(str(scratch) + ".ckpt").exists()
    run = mlflow.MlflowClient().get_run((root / "ii_scratch.pt.id").read_text().strip())
    assert {"loss", "val_precision", "val_recall", "final_val_recall"} <= set(run.data.metrics)
    assert run.data.params["matcher"] == "LG (f.s.)" and run.data.tags["stage"] == "matcher"

    tuned = train(setup, "Ours", "finetune", str(scratch), "ours_finetune.pt")
    _, info = load_matcher(tuned)
    assert info.init_source.startswith("LG (f.s.) Image-Image: trained:einexus LightGlue")
    assert info.student_source == "trained:unit test" and info.label == "LG (f.t.)"

    features = root / "eval_images.h5"
    evaluate_steps.image_features_step(
        params(), root / "superpoint.pt", setup["pairs"], setup["seqs"], features, root / "f.id"
    )
    out = {k: root / f"rpe_lg.{k}" for k in ("csv", "summary", "id")}
    evaluate_steps.rpe_step(
        params(),
        "Ours",
        root / "superpoint.pt",
        features,
        root / "student.pt",
        setup["pairs"],
        setup["seqs"],
        100,
        out["csv"],
        out["summary"],
        out["id"],
        tuned,
    )
    summary = pd.read_csv(out["summary"], keep_default_na=False).iloc[0]
    assert summary["matcher"] == "LG (f.t.)" and summary["num_items"] == 12
    assert summary["matcher_source"].startswith("trained:einexus LightGlue, 2 steps")
    assert "; init LG (f.s.) Image-Image" in summary["matcher_source"]
    figure = root / "figure_matches.png"
    p = params() | {"benchmark": {"figure_pairs": 2}}
    figure_matches_step(
        p,
        "Ours",
        root / "superpoint.pt",
        features,
        root / "student.pt",
        tuned,
        setup["pairs"],
        setup["seqs"],
        100,
        figure,
    )
    assert figure.stat().st_size > 10_000
    with pytest.raises(DataError, match="trained on"):
        evaluate_steps.rpe_step(
            params(),
            "Image-Image",
            root / "superpoint.pt",
            features,
            None,
            setup["pairs"],
            setup["seqs"],
            100,
            out["csv"],
            out["summary"],
            out["id"],
            tuned,
        )


def test_nms_topk_sweep_equals_the_evaluation_at_its_setting(setup):
    """At the evaluation's own (NMS 2, top-32), on all pairs, the sweep must reproduce rpe_step's AUC@20 by
    MNN and by LightGlue; the other settings differ in their keypoint counts."""
    root = setup["root"]
    tuned = train(setup, "Ours", "scratch", None, "ours_sweep.pt")
    features = root / "sweep_images.h5"
    evaluate_steps.image_features_step(
        params(), root / "superpoint.pt", setup["pairs"], setup["seqs"], features, root / "sf.id"
    )
    auc = {}
    for name, matcher in (("mnn", None), ("lg", tuned)):
        out = {k: root / f"sweep_{name}.{k}" for k in ("csv", "summary", "id")}
        evaluate_steps.rpe_step(
            params(), "Ours", root / "superpoint.pt", features, root / "student.pt", setup["pairs"],
            setup["seqs"], 100, out["csv"], out["summary"], out["id"], matcher,
        )  # fmt: skip
        auc[name] = pd.read_csv(out["summary"]).iloc[0]["rpe_auc@20"] / 100
    p = params()
    p["evaluation"]["nms_topk"] = {
        "extractor": "superpoint", "nms_radii": [0, 2], "top_k": [8, 32], "num_pairs": 20, "num_frames": 2
    }  # fmt: skip
    csv, png, run_id = root / "sweep.csv", root / "sweep.png", root / "sweep.id"
    models = (root / "superpoint.pt", root / "student.pt", tuned)
    figure_nms_topk_step(p, *models, setup["pairs"], setup["seqs"], 100, csv, png, run_id)
    sweep = pd.read_csv(csv)
    assert len(sweep) == 3 * 4 and png.stat().st_size > 10_000
    at = sweep[(sweep["nms_radius"] == 2) & (sweep["top_k"] == 32)].set_index("metric")["value"]
    # NaN on both sides where every pair failed (count_failures false: an AUC over no pairs)
    assert at["rpe_auc@20_mnn"] == pytest.approx(auc["mnn"], abs=1e-12, nan_ok=True)
    assert at["rpe_auc@20_lg"] == pytest.approx(auc["lg"], abs=1e-12, nan_ok=True)
    assert sweep["num_items"].max() == 12 and sweep["paper"].isna().all()  # the paper has no k = 8 or 32
    run = mlflow.MlflowClient().get_run(run_id.read_text().strip())
    logged = run.data.metrics.get("rpe_auc_at_20_lg/nms2_k32", math.nan)  # a NaN is not logged
    assert logged == pytest.approx(auc["lg"], nan_ok=True)


def test_lightglue_curve_ends_where_rpe_with_its_matcher_does(setup):
    """Points at steps 0, 1, 2 and MNN; the last point is rpe_step's AUC@20 with the saved matcher, and its
    validation precision and recall are the training's final ones."""
    root = setup["root"]
    features = root / "curve_images.h5"
    evaluate_steps.image_features_step(
        params(), root / "superpoint.pt", setup["pairs"], setup["seqs"], features, root / "cf.id"
    )
    p = params()
    curve_cfg = {"extractor": "superpoint", "init": "scratch", "steps": 2, "every": 1, "num_pairs": 20}
    p["lightglue"]["curve"] = curve_cfg
    out = {k: root / f"curve.{k}" for k in ("pt", "csv", "png", "id")}
    lightglue_curve_step(
        p, "scratch", None, root / "superpoint.pt", root / "images.h5", root / "events.h5",
        root / "student.pt", setup["pairs"], setup["seqs"], features, setup["pairs"], setup["seqs"], 100,
        out["pt"], out["csv"], out["png"], out["id"],
    )  # fmt: skip
    curve = pd.read_csv(out["csv"])
    lg = curve[curve["matcher"] == "LG (f.s.)"]
    assert lg["step"].tolist() == [0, 1, 2] and (curve["matcher"] == "MNN").sum() == 1
    assert curve["num_pairs"].eq(12).all() and out["png"].stat().st_size > 10_000
    assert not (root / "curve.pt.curve.json").exists() and not (root / "curve.pt.ckpt").exists()
    run = mlflow.MlflowClient().get_run(out["id"].read_text().strip())
    assert run.data.metrics["test_rpe_auc_at_20"] == pytest.approx(lg["rpe_auc@20"].iloc[-1], nan_ok=True)
    mnn = curve.loc[curve["matcher"] == "MNN", "rpe_auc@20"].iloc[0]
    assert run.data.metrics["test_rpe_auc_at_20_mnn"] == pytest.approx(mnn, nan_ok=True)
    for column in ("val_precision", "val_recall"):
        assert lg[column].between(0.0, 1.0).all()
        assert curve.loc[curve["matcher"] == "MNN", column].isna().all()
        assert lg[column].iloc[-1] == pytest.approx(run.data.metrics[f"final_{column}"])
    logged = mlflow.MlflowClient().get_metric_history(run.info.run_id, "val_recall")
    assert sorted(m.step for m in logged) == [0, 1, 2]
    summary = {k: root / f"curve_rpe.{k}" for k in ("csv", "summary", "id")}
    evaluate_steps.rpe_step(
        params(), "Ours", root / "superpoint.pt", features, root / "student.pt", setup["pairs"],
        setup["seqs"], 100, summary["csv"], summary["summary"], summary["id"], out["pt"],
    )  # fmt: skip
    expected = pd.read_csv(summary["summary"]).iloc[0]["rpe_auc@20"]
    assert lg["rpe_auc@20"].iloc[-1] == pytest.approx(expected, nan_ok=True)


def test_match_labels_follow_the_ground_truth():
    matches = np.array([[0, 2], [1, 0], [2, 1]])
    gt0 = np.array([2, UNMATCHED, IGNORE])
    assert match_labels(matches, gt0).tolist() == ["correct", "wrong", "unknown"]
    assert match_labels(np.zeros((0, 2), np.int64), gt0).tolist() == []


def test_bad_inits_are_one_line_errors(setup):
    with pytest.raises(EinexusError, match="needs --init-from"):
        train(setup, "Image-Image", "finetune", None, "bad.pt")
    with pytest.raises(EinexusError, match="takes no --init-from"):
        train(setup, "Image-Image", "scratch", "x.pt", "bad.pt")
    with pytest.raises(EinexusError, match="needs event features"):
        steps.lightglue_step(
            params(),
            "Ours",
            "scratch",
            None,
            setup["root"] / "superpoint.pt",
            setup["root"] / "images.h5",
            None,
            None,
            setup["pairs"],
            setup["seqs"],
            setup["root"] / "bad.pt",
            setup["root"] / "bad.id",
        )
    with pytest.raises(DataError, match="does not fit LightGlue for 256-d descriptors"):
        train(setup, "Image-Image", "finetune", "bundled:disk_lightglue.pth", "bad.pt")


def released_checkpoint(path: Path, input_dim: int) -> Path:
    """A LightGlue in the released layout (``self_attn.{i}``, ``cross_attn.{i}``, ``log_assignment.{i}.r``),
    seeded, for ``input_dim``-d descriptors: a stand-in for an official file."""
    torch.manual_seed(7)
    state = {}
    for key, value in new_lightglue(input_dim).state_dict().items():
        parts = key.split(".")
        if parts[0] == "transformers":
            key = ".".join([parts[2], parts[1], *parts[3:]])
        state[key] = value
    for i in range(9):
        state[f"log_assignment.{i}.r"] = torch.ones(1)
    del state["confidence_thresholds"]
    torch.save(state, path)
    return path


def test_released_matcher_is_the_official_checkpoint_evaluated_untrained(setup):
    """LG (released): the official weights unchanged, in a matcher file per method that rpe_step reads like a
    trained one; its summary names it, and it is refused for features other than its own."""
    root = setup["root"]
    official = released_checkpoint(root / "released_lightglue.pth", 256)
    files = {}
    for method, student in (("Image-Image", None), ("Ours", root / "student.pt")):
        out = root / f"{method}_released.pt"
        steps.released_matcher_step(
            params(), method, str(official), root / "superpoint.pt", student, out, root / f"{method}.id"
        )
        model, info = load_matcher(out)
        assert (info.method, info.init, info.label) == (method, "released", "LG (released)")
        assert info.init_source == "official:released_lightglue.pth"
        assert info.student_source == ("trained:unit test" if student else "")
        expected = load_official_lightglue(official, 256).state_dict()
        assert all(torch.equal(v, expected[k]) for k, v in model.state_dict().items())
        run = mlflow.MlflowClient().get_run((root / f"{method}.id").read_text().strip())
        assert run.data.params["matcher"] == "LG (released)" and run.data.tags["stage"] == "matcher"
        files[method] = out
    features = root / "released_images.h5"
    evaluate_steps.image_features_step(
        params(), root / "superpoint.pt", setup["pairs"], setup["seqs"], features, root / "rf.id"
    )
    for method, student in (("Image-Image", None), ("Ours", root / "student.pt")):
        out = {k: root / f"rpe_released_{method}.{k}" for k in ("csv", "summary", "id")}
        evaluate_steps.rpe_step(
            params(), method, root / "superpoint.pt", features, student, setup["pairs"], setup["seqs"], 100,
            out["csv"], out["summary"], out["id"], files[method],
        )  # fmt: skip
        summary = pd.read_csv(out["summary"], keep_default_na=False).iloc[0]
        assert summary["matcher"] == "LG (released)" and summary["num_items"] == 12
        assert summary["matcher_source"] == (
            "released LightGlue, not trained here; init official:released_lightglue.pth"
        )
    with pytest.raises(DataError, match="trained on"):  # the Ours file names the student's features
        evaluate_steps.rpe_step(
            params(), "Image-Image", root / "superpoint.pt", features, None, setup["pairs"], setup["seqs"],
            100, root / "bad.csv", root / "bad.summary", root / "bad.id", files["Ours"],
        )  # fmt: skip
    with pytest.raises(EinexusError, match="needs student"):
        steps.released_matcher_step(
            params(), "Ours", str(official), root / "superpoint.pt", None, root / "bad.pt", root / "bad.id"
        )
    with pytest.raises(EinexusError, match="unknown LightGlue training init 'released'"):
        train(setup, "Image-Image", "released", str(official), "bad.pt")
    with pytest.raises(DataError, match="does not fit LightGlue for 256-d descriptors"):
        steps.released_matcher_step(
            params(), "Image-Image", str(released_checkpoint(root / "other.pth", 128)),
            root / "superpoint.pt", None, root / "bad.pt", root / "bad.id",
        )  # fmt: skip
