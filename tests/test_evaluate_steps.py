"""The evaluation steps end to end on a tiny sequence with randomly initialised models."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest
import torch
from tiny_sequences import EVENTS_FROM, FRAME_T, save_tiny_models, write_tiny_pairs, write_tiny_sequence

from einexus import tracking
from einexus.data.reconstructed import Reconstruction
from einexus.data.sequence import Sequence
from einexus.errors import DataError, EinexusError
from einexus.evaluate import image_store, jobs, pose, similarity
from einexus.evaluate.summary import SUMMARY_COLUMNS
from einexus.features import DetectionConfig
from einexus.models.reconstruction import build_reconstructor, save_reconstructor
from einexus.models.registry import new_image_extractor, save_image_extractor
from einexus.steps import evaluate as steps
from einexus.steps import reconstruction

torch.set_num_threads(1)

NUM_BINS = 3


def params(num_frames: int = 6, count_failures: bool = False) -> dict:
    return {
        "seed": 0,
        "einexus_version": "test",
        "evaluation": {
            "k": 64,
            "border": 4,
            "nms_radius": 4,
            "matcher": {"dual_softmax": True, "temperature": 0.1, "threshold": 0.0},
            "min_matches": 5,
            "count_failures": count_failures,
            "event_mask_quirk": False,
            "similarity": {"num_frames": num_frames, "infer_dt_ms": [50, 100, 200]},
        },
    }


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("evaluate")
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
        mp.setenv("TQDM_MININTERVAL", "0")
        mp.chdir(root)
        tracking.init_tracking(root / "artifacts", stages=("evaluate",))
        info = save_tiny_models(root, NUM_BINS)
        seqs = [write_tiny_sequence(root / f"seq_{k}.h5", f"seq_{k}", s) for s, k in enumerate("ab")]
        pairs = write_tiny_pairs(root / "pairs.csv", seqs, [(1, 4), (3, 6), (3, 8), (5, 9), (7, 10), (7, 11)])
        images = root / "images.h5"  # num_frames 100: every eligible frame, whatever a test selects
        steps.image_features_step(
            params(num_frames=100), root / "superpoint.pt", pairs, seqs, images, root / "images.run_id"
        )
        yield {"root": root, "seqs": seqs, "pairs": pairs, "info": info, "images": images}
    mlflow.set_tracking_uri(previous)


def outputs(root: Path, tag: str) -> dict[str, Path]:
    return {
        k: root / tag / f"{k}.{ext}" for k, ext in (("out", "csv"), ("summary", "csv"), ("run_id", "txt"))
    }


def check_run(o: dict[str, Path], task: str) -> tuple[pd.DataFrame, pd.Series, mlflow.entities.Run]:
    items = pd.read_csv(o["out"])
    summary = pd.read_csv(o["summary"], keep_default_na=False)
    assert list(summary.columns) == SUMMARY_COLUMNS[task] and len(summary) == 1
    s = summary.iloc[0]
    run_id = o["run_id"].read_text().strip()
    assert s["run_id"] == run_id and s["dataset"] == "mvsec" and s["task"] == task
    assert s["num_items"] == len(items) and s["num_ok"] == (items["status"] == "ok").sum()
    run = mlflow.MlflowClient().get_run(run_id)
    assert run.info.status == "FINISHED" and run.data.tags["stage"] == "evaluate"
    assert run.data.params["dataset"] == "mvsec" and run.data.params["task"] == task
    assert run.data.params["evaluation.k"] == "64"
    assert run.data.metrics["num_items"] == len(items)
    names = sorted(a.path for a in mlflow.MlflowClient().list_artifacts(run_id))
    assert names == sorted([o["out"].name, o["summary"].name])
    assert not list(o["out"].parent.glob(".*.tmp"))
    return items, s, run


def test_rpe_ours_end_to_end(setup):
    o = outputs(setup["root"], "rpe_ours")
    steps.rpe_step(
        params(),
        "Ours",
        setup["root"] / "superpoint.pt",
        setup["images"],
        setup["root"] / "student.pt",
        setup["pairs"],
        setup["seqs"],
        50,
        o["out"],
        o["summary"],
        o["run_id"],
    )
    items, s, run = check_run(o, "rpe")
    assert list(items.columns) == jobs.PAIR_COLUMNS + pose.METRIC_COLUMNS and len(items) == 12
    first = items[items["view0"] == 1]
    assert (first["status"] == "no_events").all() and np.isinf(first["pose_error"]).all()
    rest = items[items["view0"] != 1]
    assert (rest["num_events"] > 0).all() and set(rest["status"]) <= {
        "ok",
        "no_keypoints",
        "too_few_matches",
        "ransac_failed",
    }
    assert "no_events:2" in s["failures"] and s["count_failures"] == False  # noqa: E712
    assert (s["extractor"], s["method"], s["matcher"]) == ("superpoint", "Ours", "MNN")
    assert (s["representation"], s["train_dt_ms"], s["infer_dt_ms"]) == ("voxel", 100, 50)
    assert (s["losses"], s["teacher_source"], s["student_source"]) == (
        "feats+score+desc",
        "test:superpoint",
        "trained:unit test",
    )
    p = run.data.params
    assert (p["method"], p["dt_ms"], p["infer_dt_ms"], p["losses"]) == (
        "Ours",
        "100",
        "50",
        "feats+score+desc",
    )
    assert p["weights_source"] == "test:superpoint" and p["representation"] == "voxel"


def test_rpe_teacher_on_events_and_image_image(setup):
    root = setup["root"]
    o = outputs(root, "rpe_teacher")
    steps.rpe_step(
        params(count_failures=True),
        "Teacher on events",
        root / "superpoint.pt",
        setup["images"],
        None,
        setup["pairs"],
        setup["seqs"],
        100,
        o["out"],
        o["summary"],
        o["run_id"],
    )
    items, s, run = check_run(o, "rpe")
    assert (s["representation"], s["train_dt_ms"], s["losses"], s["student_source"]) == (
        "count_image",
        "",
        "",
        "",
    )
    assert s["count_failures"] == True and run.data.params["dt_ms"] == "none"  # noqa: E712
    assert (items.loc[items["view0"] == 1, "status"] == "no_events").all()

    o = outputs(root, "rpe_image")
    steps.rpe_step(
        params(),
        "Image-Image",
        root / "superpoint.pt",
        setup["images"],
        None,
        setup["pairs"],
        setup["seqs"],
        100,
        o["out"],
        o["summary"],
        o["run_id"],
    )
    items, s, run = check_run(o, "rpe")
    assert "no_events" not in set(items["status"]) and items["num_events"].isna().all()
    assert (items["num_kpts0"] > 0).all() and s["infer_dt_ms"] == "" and s["representation"] == ""
    assert run.data.params["infer_dt_ms"] == "none"


def test_a_reconstruction_baseline_is_evaluated_on_its_frames_by_the_image_pipeline(setup):
    """Reconstruct each sequence with a (random) FireNet, put E_I on its frames, then RPE and similarity:
    side 0 is the reconstruction of view 0's frame, no event window is read, the network is named."""
    root = setup["root"]
    tracking.init_tracking(root / "artifacts", stages=("baselines",))
    torch.manual_seed(0)
    save_reconstructor(root / "firenet.pt", build_reconstructor("firenet"), "trained:unit test FireNet")
    recon = []
    for seq in setup["seqs"]:
        out = root / "recon" / seq.name
        reconstruction.reconstruct_step({"seed": 0}, "firenet", root / "firenet.pt", seq, out, root / "r.id")
        recon.append(out)
    store = root / "recon_features.h5"
    reconstruction.reconstructed_features_step(
        params(100), root / "superpoint.pt", recon, setup["pairs"], setup["seqs"], store, root / "f.id"
    )
    o = outputs(root, "rpe_firenet")
    args = (root / "superpoint.pt", setup["images"], None, setup["pairs"], setup["seqs"], 100)
    steps.rpe_step(params(), "FireNet", *args, o["out"], o["summary"], o["run_id"], reconstructed_file=store)
    items, s, run = check_run(o, "rpe")
    assert "no_events" not in set(items["status"]) and items["num_events"].isna().all()
    assert (s["method"], s["matcher"], s["infer_dt_ms"]) == ("FireNet", "MNN", "")
    assert s["student_source"] == "trained:unit test FireNet" and run.data.params["method"] == "FireNet"
    with (
        Sequence.open(setup["seqs"][0]) as seq,
        image_store.ImageFeatureStore.open(
            store, "test:superpoint", DetectionConfig(k=64), "FireNet"
        ) as opened,
    ):
        view0 = int(pd.read_csv(setup["pairs"], comment="#")["image0_index"].iloc[0])
        from_store = opened.get(seq.name, view0)
        with Reconstruction.open(recon[0], seq.image_t) as frames:
            assert not np.array_equal(frames.image(view0), seq.image(view0))  # a reconstruction, no frame
    first = items.iloc[0]
    assert first["num_kpts0"] == len(from_store)

    o = outputs(root, "similarity_firenet")
    steps.similarity_step(
        params(), "FireNet", root / "superpoint.pt", setup["images"], None, setup["seqs"], 100,
        o["out"], o["summary"], o["run_id"], reconstructed_file=store,
    )  # fmt: skip
    items, s, _ = check_run(o, "similarity")
    assert "no_events" not in set(items["status"]) and s["method"] == "FireNet"

    o = outputs(root, "mixed_up")
    out = (o["out"], o["summary"], o["run_id"])
    with pytest.raises(DataError, match="holds features of real frames, but the job expects reconstructions"):
        steps.rpe_step(params(), "FireNet", *args, *out, reconstructed_file=setup["images"])
    with pytest.raises(EinexusError, match="'Image-Image' takes no reconstructed features"):
        steps.rpe_step(params(), "Image-Image", *args, *out, reconstructed_file=store)
    with pytest.raises(EinexusError, match="'HyperE2VID' needs reconstructed features"):
        steps.rpe_step(params(), "HyperE2VID", *args, *out)
    assert not o["out"].exists()


def test_similarity_end_to_end_with_the_same_frames_for_every_dt(setup):
    root = setup["root"]
    tables = {}
    for dt in (50, 200):
        o = outputs(root, f"sim_ours_{dt}")
        steps.similarity_step(
            params(num_frames=6),
            "Ours",
            root / "superpoint.pt",
            setup["images"],
            root / "student.pt",
            setup["seqs"],
            dt,
            o["out"],
            o["summary"],
            o["run_id"],
        )
        items, s, _ = check_run(o, "similarity")
        assert list(items.columns) == jobs.FRAME_COLUMNS + similarity.METRIC_COLUMNS
        assert len(items) == 6 and s["infer_dt_ms"] == dt
        tables[dt] = items
    cols = ["sequence", "image_index"]
    pd.testing.assert_frame_equal(tables[50][cols], tables[200][cols])
    # the largest configured dt (200 ms) fits after the first event (1.25 s): frames from 1.5 s on
    assert (tables[50]["image_t"] >= EVENTS_FROM + 0.2 - 1e-9).all()
    assert set(tables[50]["sequence"]) == {"seq_a", "seq_b"}
    assert (tables[200]["num_events"] > tables[50]["num_events"]).all()

    o = outputs(root, "sim_teacher")
    steps.similarity_step(
        params(num_frames=3),
        "Teacher on events",
        root / "superpoint.pt",
        setup["images"],
        None,
        setup["seqs"],
        100,
        o["out"],
        o["summary"],
        o["run_id"],
    )
    items, s, _ = check_run(o, "similarity")
    assert len(items) == 3 and s["method"] == "Teacher on events"
    ok = items[items["status"] == "ok"]
    assert (ok["repeatability@3"] >= ok["repeatability@1"]).all()


def test_select_frames_is_even_and_deterministic(setup):
    with Sequence.open(setup["seqs"][0]) as a, Sequence.open(setup["seqs"][1]) as b:
        seqs = {"seq_a": a, "seq_b": b}
        frames = jobs.select_frames(seqs, 4, 0.2)
        assert frames == jobs.select_frames(seqs, 4, 0.2)
        eligible = [i for i, t in enumerate(FRAME_T) if t - 0.2 >= a.first_event_t]
        pool = [("seq_a", i) for i in eligible] + [("seq_b", i) for i in eligible]
        assert frames[0] == pool[0] and frames[-1] == pool[-1] and len(set(frames)) == 4
        assert len(jobs.select_frames(seqs, 100, 0.2)) == len(pool)
        assert jobs.select_frames(seqs, 4, 10.0) == []


def test_feature_cache_computes_once_and_forgets_after_the_last_use():
    calls = Counter()

    def compute(key):
        calls[key] += 1
        return key * 10

    cache = jobs.FeatureCache(Counter(["a", "a", "b", "a"]))
    assert [cache.get(k, lambda k=k: compute(k)) for k in ["a", "b", "a"]] == ["a" * 10, "b" * 10, "a" * 10]
    assert len(cache) == 1  # "b" is done, "a" has one use left
    assert cache.get("a", lambda: compute("a")) == "a" * 10 and len(cache) == 0
    assert calls == {"a": 1, "b": 1}


def test_bad_calls_are_one_line_errors(setup, tmp_path):
    root = setup["root"]
    o = outputs(tmp_path, "bad")
    ext, stu, images = root / "superpoint.pt", root / "student.pt", setup["images"]
    with pytest.raises(EinexusError, match="unknown method"):
        steps.similarity_step(params(), "Image-Image", ext, images, None, setup["seqs"], 50, *o.values())
    with pytest.raises(EinexusError, match="needs a student file"):
        steps.rpe_step(params(), "Ours", ext, images, None, setup["pairs"], setup["seqs"], 50, *o.values())
    with pytest.raises(EinexusError, match="takes no student file"):
        steps.rpe_step(
            params(), "Teacher on events", ext, images, stu, setup["pairs"], setup["seqs"], 50, *o.values()
        )
    other = new_image_extractor("superpoint")
    other.weights_source = "official:other.pth"
    save_image_extractor(other, "superpoint", tmp_path / "other.pt")
    with pytest.raises(DataError, match="distilled from teacher weights"):
        steps.rpe_step(
            params(),
            "Ours",
            tmp_path / "other.pt",
            images,
            stu,
            setup["pairs"],
            setup["seqs"],
            50,
            *o.values(),
        )
    with pytest.raises(DataError, match="made with weights 'test:superpoint'"):
        steps.rpe_step(
            params(),
            "Teacher on events",
            tmp_path / "other.pt",
            images,
            None,
            setup["pairs"],
            setup["seqs"],
            50,
            *o.values(),
        )
    with pytest.raises(DataError, match="made with k=64, but the evaluation uses 32"):
        bad = params()
        bad["evaluation"]["k"] = 32
        steps.rpe_step(bad, "Image-Image", ext, images, None, setup["pairs"], setup["seqs"], 50, *o.values())
    with pytest.raises(DataError, match="not a readable HDF5 file"):
        steps.rpe_step(
            params(), "Image-Image", ext, setup["pairs"], None, setup["pairs"], setup["seqs"], 50, *o.values()
        )
    with pytest.raises(DataError, match="not among the test sequence files"):
        steps.rpe_step(
            params(), "Image-Image", ext, images, None, setup["pairs"], setup["seqs"][:1], 50, *o.values()
        )
    lines = setup["pairs"].read_text().splitlines(keepends=True)
    header_only = tmp_path / "header_only.csv"  # the comments and the column names, no pair
    header_only.write_text("".join(lines[: next(k for k, line in enumerate(lines) if line[0] != "#") + 1]))
    (tmp_path / "empty.csv").write_bytes(b"")
    for pairs, problem in (
        (header_only, "holds a header line but no pairs"),
        (tmp_path / "empty.csv", "0 bytes"),
    ):
        with pytest.raises(DataError, match=f"^{re.escape(str(pairs))}: .*{problem}"):
            steps.rpe_step(params(), "Image-Image", ext, images, None, pairs, setup["seqs"], 50, *o.values())
    assert not any(p.exists() for p in o.values())


def test_image_side_is_computed_once_per_frame_and_event_windows_once_per_job(setup, monkeypatch, tmp_path):
    root = setup["root"]
    calls: Counter = Counter()

    def counting(name, fn):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)

        return wrapper

    monkeypatch.setattr(image_store, "image_features", counting("image", image_store.image_features))
    monkeypatch.setattr(jobs, "student_window_features", counting("events", jobs.student_window_features))
    store = tmp_path / "images.h5"
    steps.image_features_step(
        params(num_frames=3), root / "superpoint.pt", setup["pairs"], setup["seqs"], store, tmp_path / "id"
    )
    # per sequence, pair frames 1, 3, 5, 7 and 4, 6, 8, 9, 10, 11; three similarity frames fall among them
    with Sequence.open(setup["seqs"][0]) as a, Sequence.open(setup["seqs"][1]) as b:
        sim = jobs.select_frames({"seq_a": a, "seq_b": b}, 3, 0.2)
    assert set(sim) <= {(s, i) for s in ("seq_a", "seq_b") for i in (1, 3, 4, 5, 6, 7, 8, 9, 10, 11)}
    assert calls == {"image": 20}
    run = mlflow.MlflowClient().get_run((tmp_path / "id").read_text().strip())
    assert run.data.metrics["num_frames"] == 20 and run.data.params["weights_source"] == "test:superpoint"
    calls.clear()
    o = outputs(root, "rpe_count")
    steps.rpe_step(
        params(),
        "Ours",
        root / "superpoint.pt",
        store,
        root / "student.pt",
        setup["pairs"],
        setup["seqs"],
        50,
        o["out"],
        o["summary"],
        o["run_id"],
    )
    assert calls == {"events": 8}  # windows at frames 1, 3, 5, 7 of each sequence (1 is empty)
    with image_store.ImageFeatureStore.open(store, "test:superpoint", DetectionConfig(k=64)) as opened:
        with pytest.raises(DataError, match="no features of frame 2 of sequence 'seq_a'"):
            opened.get("seq_a", 2)


def _relabelled(setup, dataset: str, names: str) -> list[Path]:
    """Copies of the tiny sequences whose ``dataset`` attribute says ``dataset`` (one letter per copy)."""
    import shutil

    import h5py

    out = []
    for seq, relabel in zip(setup["seqs"], names, strict=True):
        copy = setup["root"] / f"{dataset}_{relabel}" / seq.name
        copy.parent.mkdir(exist_ok=True)
        shutil.copy(seq, copy)
        if relabel == "y":
            with h5py.File(copy, "r+") as f:
                f.attrs["dataset"] = dataset
        out.append(copy)
    return out


def test_the_dataset_of_a_job_is_its_sequences_own(setup):
    o = outputs(setup["root"], "rpe_ec")
    seqs = _relabelled(setup, "ec", "yy")
    args = ("Image-Image", setup["root"] / "superpoint.pt", setup["images"], None, setup["pairs"])
    steps.rpe_step(params(), *args, seqs, 50, o["out"], o["summary"], o["run_id"])
    summary = pd.read_csv(o["summary"], keep_default_na=False).iloc[0]
    run = mlflow.MlflowClient().get_run(o["run_id"].read_text().strip())
    assert summary["dataset"] == "ec" and run.data.params["dataset"] == "ec"
    assert run.data.params["job"].startswith("ec_rpe_superpoint")
    mixed = outputs(setup["root"], "rpe_mixed")
    with pytest.raises(EinexusError, match=r"several datasets \(\['ec', 'mvsec'\]\)"):
        steps.rpe_step(
            params(),
            *args,
            _relabelled(setup, "ec", "yn"),
            50,
            mixed["out"],
            mixed["summary"],
            mixed["run_id"],
        )
    assert not mixed["summary"].exists()
