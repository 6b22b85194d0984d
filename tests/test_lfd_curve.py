"""The distillation curve on tiny sequences: its points, its end at lfd_step's student, resume, figure."""

from __future__ import annotations

import mlflow
import numpy as np
import pandas as pd
import pytest
import torch
from tiny_sequences import tiny_lfd_section, write_tiny_pairs, write_tiny_sequence

from einexus import tracking
from einexus.errors import EinexusError
from einexus.models.registry import new_image_extractor, save_image_extractor
from einexus.models.student_io import load_student
from einexus.steps import evaluate as evaluate_steps
from einexus.steps import lfd_curve
from einexus.steps.lfd import lfd_step, teacher_cache_step
from einexus.train import lfd as train_lfd
from einexus.train.lfd import Curve

torch.set_num_threads(1)

EVERY, TOTAL = 4, 6  # 24 views, batch 4, one epoch: points at 0, 4 and the last step, 6
INFER_DT_MS = 100


def params() -> dict:
    lfd = tiny_lfd_section(epochs=1)
    lfd["student"]["dilations"] = {}
    lfd["ablations"].update(losses=[], dt_ms=[200])
    lfd["curve"] = {"every": EVERY, "num_pairs": 20}  # more than the 12 test pairs: all of them
    return {
        "seed": 0,
        "einexus_version": "test",
        "lfd": lfd,
        "evaluation": {
            "k": 32,
            "border": 4,
            "nms_radius": 4,
            "matcher": {"dual_softmax": True, "temperature": 0.1, "threshold": 0.0},
            "min_matches": 5,
            "count_failures": False,
            "event_mask_quirk": False,
            "similarity": {"num_frames": 2, "infer_dt_ms": [100]},
        },
    }


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("lfd_curve")
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
        tracking.init_tracking(root / "artifacts")
        train = [write_tiny_sequence(root / f"train{k}.h5", f"train{k}", seed=k) for k in range(2)]
        test = [
            write_tiny_sequence(root / f"test_{k}.h5", f"test_{k}", seed=5 + n) for n, k in enumerate("ab")
        ]
        pairs = write_tiny_pairs(root / "pairs.csv", test, [(3, 5), (4, 6), (5, 8), (6, 9), (7, 10), (8, 11)])
        torch.manual_seed(0)
        teacher = new_image_extractor("superpoint")
        teacher.weights_source = "random-init:test"
        save_image_extractor(teacher, "superpoint", root / "superpoint.pt")
        p = params()
        teacher_cache_step(p, root / "superpoint.pt", train, root / "cache.h5", root / "cache.id")
        features = root / "images.h5"
        evaluate_steps.image_features_step(p, root / "superpoint.pt", pairs, test, features, root / "f.id")
        env = {"root": root, "train": train, "test": test, "pairs": pairs, "features": features}
        env["random"] = run_curve(env, "random", "random")
        yield env
    mlflow.set_tracking_uri(previous)


def run_curve(env: dict, init: str, name: str) -> dict:
    root = env["root"]
    out = {"student": root / f"{name}.pt", "csv": root / f"{name}.csv", "id": root / f"{name}.csv.id"}
    lfd_curve.lfd_curve_step(
        params(), init, root / "superpoint.pt", root / "cache.h5", env["train"], env["features"],
        env["pairs"], env["test"], INFER_DT_MS, out["student"], out["csv"], out["id"],
    )  # fmt: skip
    return out | {"curve": pd.read_csv(out["csv"])}


def rpe_auc(env: dict, method: str, student) -> float:
    root = env["root"]
    out = {k: root / f"rpe_{method}.{k}" for k in ("csv", "summary", "id")}
    evaluate_steps.rpe_step(
        params(), method, root / "superpoint.pt", env["features"], student, env["pairs"], env["test"],
        INFER_DT_MS, out["csv"], out["summary"], out["id"],
    )  # fmt: skip
    return float(pd.read_csv(out["summary"]).iloc[0]["rpe_auc@20"])


def test_the_curve_has_a_point_at_step_0_every_every_steps_and_the_last(setup):
    out = setup["random"]
    curve = out["curve"]
    ours = curve[curve["method"] == "Ours"]
    assert ours["step"].tolist() == [0, EVERY, TOTAL]
    assert sorted(curve.loc[curve["method"] != "Ours", "method"]) == ["Image-Image", "Teacher on events"]
    assert curve["step"].isna().sum() == 2  # the reference lines have no step
    assert ours["val_repeatability@1"].between(0.0, 1.0).all() and ours["val_vda@1"].between(0, 180).all()
    auc = ours["rpe_auc@20"]  # NaN where every test pair failed (count_failures false: over no pairs)
    assert (auc.between(0.0, 100.0) | auc.isna()).all()
    assert curve["num_pairs"].eq(12).all() and curve["extractor"].eq("superpoint").all()
    assert curve["init"].eq("random").all() and curve["main"].all()
    assert ours["student_source"].str.startswith(f"trained:einexus LFD, {TOTAL} steps").all()
    assert curve.loc[curve["method"] != "Ours", "student_source"].isna().all()  # the lines have no student
    # nothing left to resume from, and the points file is gone once the CSV is written
    assert not out["student"].with_name(out["student"].name + ".ckpt").exists()
    assert not out["student"].with_name(out["student"].name + ".curve.json").exists()
    client = mlflow.MlflowClient()
    run = client.get_run(out["id"].read_text().strip())
    assert run.data.tags["rule"] == "lfd_curve" and run.data.params["student_init"] == "random"
    assert curve["run_id"].eq(run.info.run_id).all()
    for metric, column in (
        ("test_rpe_auc_at_20", "rpe_auc@20"),
        ("curve_val_repeatability_at_1", "val_repeatability@1"),
        ("curve_val_vda_at_1", "val_vda@1"),
    ):
        history = sorted((m.step, m.value) for m in client.get_metric_history(run.info.run_id, metric))
        assert [s for s, _ in history] == [0, EVERY, TOTAL], metric
        assert [v for _, v in history] == pytest.approx(ours[column].tolist(), nan_ok=True), metric
    for method, name in (("Image-Image", "image_image"), ("Teacher on events", "teacher_events")):
        logged = client.get_metric_history(run.info.run_id, f"test_rpe_auc_at_20_{name}")
        value = curve.loc[curve["method"] == method, "rpe_auc@20"].iloc[0]
        assert [(m.step, m.value) for m in logged] == [(0, pytest.approx(value, nan_ok=True))]
    # the epoch validation keeps its own names and steps (epochs)
    epochs = client.get_metric_history(run.info.run_id, "val_repeatability_at_1")
    assert [m.step for m in epochs] == [1]


def test_the_curve_ends_at_lfd_steps_student_and_its_rpe(setup):
    """Same seed and parameters: the curve's student is lfd_step's, bit for bit, and its last point is that
    student's RPE AUC@20 and validation; the reference lines are rpe_step's Image-Image and Teacher on
    events."""
    root = setup["root"]
    table_student = root / "table" / "voxel_dt200_feats+score+desc.pt"
    table_student.parent.mkdir()
    plain = params()
    del plain["lfd"]["curve"]
    lfd_step(
        plain, root / "superpoint.pt", root / "cache.h5", setup["train"], "voxel", 200, "feats+score+desc",
        table_student, root / "table.id",
    )  # fmt: skip
    ours, info = load_student(table_student)
    theirs, curve_info = load_student(setup["random"]["student"])
    assert info == curve_info
    state = theirs.state_dict()
    for name, value in ours.state_dict().items():
        assert torch.equal(value, state[name]), name
    curve = setup["random"]["curve"].set_index("method")
    last = curve.loc[["Ours"]].sort_values("step").iloc[-1]
    expected = rpe_auc(setup, "Ours", table_student)  # NaN, as in the curve, if every pair failed
    assert last["rpe_auc@20"] == pytest.approx(expected, abs=1e-9, nan_ok=True)
    for method in ("Image-Image", "Teacher on events"):
        expected = rpe_auc(setup, method, None)
        assert curve.loc[method, "rpe_auc@20"] == pytest.approx(expected, abs=1e-9, nan_ok=True)
    final = mlflow.MlflowClient().get_run((root / "table.id").read_text().strip()).data.metrics
    assert last["val_repeatability@1"] == pytest.approx(final["final_val_repeatability_at_1"])
    assert last["val_vda@1"] == pytest.approx(final["final_val_vda_at_1"])


def test_a_resumed_curve_keeps_the_points_measured_before(setup, monkeypatch):
    measured: list[int] = []
    real_auc, real_save = lfd_curve.subset_auc, train_lfd.save_checkpoint

    def counting_auc(ev, *args):
        if ev.method == "Ours":
            measured.append(ev.student.training)
        return real_auc(ev, *args)

    def killed_after_step_4(path, model, optimizer, scheduler, config, epoch, step, *rest):
        real_save(path, model, optimizer, scheduler, config, epoch, step, *rest)
        if step == EVERY:
            raise KeyboardInterrupt  # a job killed right after the checkpoint of a point

    monkeypatch.setattr(lfd_curve, "subset_auc", counting_auc)
    monkeypatch.setattr(train_lfd, "save_checkpoint", killed_after_step_4)
    with pytest.raises(KeyboardInterrupt):
        run_curve(setup, "random", "resumed")
    points = setup["root"] / "resumed.pt.curve.json"
    assert points.exists() and not (setup["root"] / "resumed.csv").exists()
    assert measured == [False, False]  # steps 0 and 4, each with the student in eval mode
    monkeypatch.setattr(train_lfd, "save_checkpoint", real_save)
    measured.clear()
    resumed = run_curve(setup, "random", "resumed")["curve"]
    assert measured == [False]  # only the last step is measured again
    columns = ["method", "step", "val_repeatability@1", "val_vda@1", "rpe_auc@20"]
    pd.testing.assert_frame_equal(resumed[columns], setup["random"]["curve"][columns])
    assert not points.exists()


def test_both_inits_in_the_figures_csv_and_the_figure_is_written(setup):
    teacher = run_curve(setup, "teacher", "teacher")["curve"]
    assert teacher["init"].eq("teacher").all() and not teacher["main"].any()  # lfd.student.init: random
    ours = teacher[teacher["method"] == "Ours"]
    assert ours["step"].tolist() == [0, EVERY, TOTAL]
    assert ours["student_source"].str.startswith("trained:einexus LFD from the teacher's weights").all()
    root = setup["root"]
    csv, png, run_id = root / "figure.csv", root / "figure.png", root / "figure.id"
    lfd_curve.figure_lfd_steps_step(
        {"seed": 0, "einexus_version": "test"},
        [setup["random"]["csv"], root / "teacher.csv"],
        csv,
        png,
        run_id,
    )
    figure = pd.read_csv(csv)
    drawn = figure[figure["method"] == "Ours"]
    assert sorted(set(drawn["init"])) == ["random", "teacher"]
    assert drawn.groupby("init")["step"].apply(list).to_dict() == {
        "random": [0, EVERY, TOTAL],
        "teacher": [0, EVERY, TOTAL],
    }
    assert drawn.groupby("init")["main"].first().to_dict() == {"random": True, "teacher": False}
    references = figure[figure["method"] != "Ours"]
    assert sorted(references["method"]) == ["Image-Image", "Teacher on events"]  # once per extractor
    assert references["init"].isna().all() and references["step"].isna().all()
    assert png.stat().st_size > 10_000
    run = mlflow.MlflowClient().get_run(run_id.read_text().strip())
    assert run.data.metrics["num_curves"] == 2 and run.data.tags["rule"] == "figure_lfd_steps"


def test_the_figure_draws_one_column_per_extractor(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from einexus.report.figure_lfd_steps import plot_lfd_steps

    rows = []
    for extractor in ("disk", "superpoint"):  # drawn in the tables' order, SuperPoint first
        for init in ("random", "teacher"):
            for step in (0, 5, 10):
                rows.append(
                    {"extractor": extractor, "init": init, "main": init == "random", "method": "Ours",
                     "step": step, "val_repeatability@1": step / 100, "val_vda@1": 90 - step,
                     "rpe_auc@20": float(step), "num_pairs": 3}
                )  # fmt: skip
        for method, value in (("Image-Image", 20.0), ("Teacher on events", 4.0)):
            rows.append({"extractor": extractor, "method": method, "rpe_auc@20": value, "num_pairs": 3})
    drawn = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig: (drawn.append(fig), real_close(fig)))
    plot_lfd_steps(pd.DataFrame(rows), tmp_path / "f.png")
    fig = drawn[0]
    axes = np.array(fig.axes).reshape(3, 2)
    assert [ax.get_title() for ax in axes[0]] == ["SuperPoint", "DISK"]
    auc = axes[2, 0]
    flat = sorted(float(line.get_ydata()[0]) for line in auc.lines if len(set(line.get_ydata())) == 1)
    assert flat == [4.0, 20.0]  # the reference lines
    assert {t.get_text() for t in auc.texts} == {"Image-Image 20.0", "Teacher on events 4.0"}
    assert [len(ax.lines) for ax in axes[:2, 0]] == [2, 2]  # no reference line on the validation rows
    legend = {t.get_text() for t in fig.legends[0].get_texts()}
    assert {"Ours, random init", "Ours, teacher init", "Image-Image", "Teacher on events"} <= legend
    assert all(float(t).is_integer() for t in auc.get_xticks())
    assert (tmp_path / "f.png").stat().st_size > 10_000


def test_a_curve_needs_a_positive_interval_and_a_known_init(setup):
    with pytest.raises(EinexusError, match="at least 1 step apart"):
        Curve(0, lambda step, student, validation: {})
    with pytest.raises(EinexusError, match="unknown student init"):
        run_curve(setup, "imagenet", "bad")
