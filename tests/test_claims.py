"""The claims table: paired-bootstrap verdicts on hand-made per-item data whose answer is known.

Per-item files and their summaries are written here with the evaluation's own ``summarize``; the step tests
record each summary's numbers in a throw-away MLflow store, so the step's cross-check runs for real.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from einexus.errors import DataError, EinexusError
from einexus.evaluate.summary import SIMILARITY_MEANS, summarize, summary_metrics
from einexus.metrics import error_auc
from einexus.report import claims as C
from einexus.report.summaries import read_summary

PAIRS = 60
FRAMES = 40
SEED = 0
RESAMPLES = 1000
_serial = itertools.count()


# --- hand-made evaluations -------------------------------------------------------------------------------


def rpe_items(
    errors: np.ndarray, status: list[str] | None = None, order: np.ndarray | None = None
) -> pd.DataFrame:
    """Per-pair rows (identity columns, then the pose metrics) with the given pose errors."""
    n = len(errors)
    status = status or ["ok"] * n
    df = pd.DataFrame(
        {
            "sequence": ["indoor_flying4"] * n,
            "view0": np.arange(n),
            "view1": np.arange(n) + 7,
            "status": status,
            "inlier_ratio": [0.5] * n,
            "pose_error": [e if s == "ok" else np.nan for e, s in zip(errors, status, strict=True)],
        }
    )
    return df if order is None else df.iloc[order].reset_index(drop=True)


def similarity_items(values: dict[str, np.ndarray]) -> pd.DataFrame:
    """Per-frame rows with the given metric values (the others constant)."""
    n = len(next(iter(values.values())))
    df = pd.DataFrame({"sequence": ["indoor_flying4"] * n, "image_index": np.arange(n), "status": ["ok"] * n})
    for c in SIMILARITY_MEANS:
        df[c] = values.get(c, np.full(n, 0.5))
    df["he_inlier"] = 0.5
    df["he_error"] = 1.0
    return df


def write_evaluation(
    folder: Path, items: pd.DataFrame, task: str, run_id: str = "run", count_failures: bool = False, **meta
) -> tuple[Path, pd.DataFrame]:
    """``X.csv`` and ``X.summary.csv`` as an evaluation job writes them; returns the per-item path."""
    k = next(_serial)
    meta = {
        "dataset": "mvsec",
        "extractor": "superpoint",
        "method": "Ours",
        "matcher": "MNN",
        "teacher_source": "trained",
        "run_id": run_id,
        **meta,
    }
    path = folder / f"eval_{k}.csv"
    items.to_csv(path, index=False)
    summary = summarize(items, task, meta, count_failures)
    summary.to_csv(folder / f"eval_{k}.summary.csv", index=False)
    return path, summary


def evaluation(folder: Path, items: pd.DataFrame, task: str = "rpe", **meta) -> C.Evaluation:
    path, _ = write_evaluation(folder, items, task, **meta)
    return C.Evaluation(read_summary(path.with_name(path.stem + ".summary.csv")), pd.read_csv(path))


def rows(evaluations, missing=(), seed=SEED, refs=None, resamples=RESAMPLES) -> pd.DataFrame:
    refs = C.load_references() if refs is None else refs
    return C.build_claims(C.enumerate_claims(evaluations, missing, refs), seed, resamples)


def one(df: pd.DataFrame, **match) -> pd.Series:
    keep = np.ones(len(df), dtype=bool)
    for column, value in match.items():
        keep &= (df[column] == value).to_numpy()
    assert keep.sum() == 1, (match, df[list(match)].to_dict("records"))
    return df[keep].iloc[0]


def auc20(errors: np.ndarray) -> float:
    return 100 * error_auc(errors, [20])[0]


# --- the bootstrap ---------------------------------------------------------------------------------------


def test_clearly_better_holds_clearly_worse_is_contradicted(tmp_path):
    rng = np.random.default_rng(1)
    good, bad = rng.uniform(0, 4, PAIRS), rng.uniform(12, 40, PAIRS)
    ours = evaluation(tmp_path, rpe_items(good))
    e2vid = evaluation(tmp_path, rpe_items(bad), method="E2VID+")
    teacher = evaluation(tmp_path, rpe_items(rng.uniform(0, 2, PAIRS)), method="Teacher on events")
    df = rows([ours, e2vid, teacher])
    vs_e2vid = one(df, claim=C.CLAIMS[0])
    assert vs_e2vid["method_a"] == "Ours" and vs_e2vid["method_b"] == "E2VID+"
    assert vs_e2vid["verdict"] == C.HOLDS and vs_e2vid["ci_low"] > 0
    assert vs_e2vid["a"] == pytest.approx(auc20(good)) and vs_e2vid["b"] == pytest.approx(auc20(bad))
    assert vs_e2vid["difference"] == pytest.approx(auc20(good) - auc20(bad))
    assert vs_e2vid["ci_low"] <= vs_e2vid["difference"] <= vs_e2vid["ci_high"]
    assert vs_e2vid["num_items"] == PAIRS
    vs_teacher = one(df, claim=C.CLAIMS[3])
    assert vs_teacher["verdict"] == C.CONTRADICTED and vs_teacher["ci_high"] < 0


def test_identical_and_equally_noisy_methods_are_within_noise(tmp_path):
    rng = np.random.default_rng(2)
    errors = rng.uniform(0, 30, PAIRS)
    same = rows(
        [evaluation(tmp_path, rpe_items(errors)), evaluation(tmp_path, rpe_items(errors), method="E2VID+")]
    )
    row = one(same, claim=C.CLAIMS[0])
    assert row["difference"] == 0 and row["ci_low"] == 0 and row["ci_high"] == 0
    assert row["verdict"] == C.NOISE
    # two independent draws of one distribution: a difference, but not one the pairs can tell from noise
    a, b = rng.uniform(0, 30, PAIRS), rng.uniform(0, 30, PAIRS)
    noisy = one(
        rows([evaluation(tmp_path, rpe_items(a)), evaluation(tmp_path, rpe_items(b), method="E2VID+")]),
        claim=C.CLAIMS[0],
    )
    assert noisy["difference"] != 0 and noisy["ci_low"] < 0 < noisy["ci_high"]
    assert noisy["verdict"] == C.NOISE


def test_the_bootstrap_is_deterministic_under_the_seed(tmp_path):
    rng = np.random.default_rng(3)
    evs = [
        evaluation(tmp_path, rpe_items(rng.uniform(0, 25, PAIRS))),
        evaluation(tmp_path, rpe_items(rng.uniform(0, 30, PAIRS)), method="E2VID+"),
    ]
    first, again, other = rows(evs), rows(evs), rows(evs, seed=SEED + 1)
    pd.testing.assert_frame_equal(first, again)
    assert first["difference"].tolist() == other["difference"].tolist()  # the point does not resample
    assert first["ci_low"].tolist() != other["ci_low"].tolist()  # the interval does, from the seed
    # a claim's resamples are its own: another claim in the table leaves its interval as it was
    more = rows(
        [*evs, evaluation(tmp_path, rpe_items(rng.uniform(0, 20, PAIRS)), method="Teacher on events")]
    )
    pd.testing.assert_series_equal(
        one(more, claim=C.CLAIMS[0]), one(first, claim=C.CLAIMS[0]), check_names=False
    )


def test_pairs_are_resampled_jointly_for_both_methods(tmp_path):
    """A is better than B on every pair by a little, while pairs differ a lot from each other: only a paired
    bootstrap sees that the difference is real. Resampling each method on its own indices does not."""
    rng = np.random.default_rng(4)
    base = rng.uniform(0, 40, PAIRS)  # hard and easy pairs alike, for both methods
    a_err, b_err = 0.8 * base, base
    # B's file lists the pairs in another order: they are matched by their identity, not by row
    shuffled = rng.permutation(PAIRS)
    evs = [
        evaluation(tmp_path, rpe_items(a_err)),
        evaluation(tmp_path, rpe_items(b_err, order=shuffled), method="E2VID+"),
    ]
    row = one(rows(evs), claim=C.CLAIMS[0])
    assert row["verdict"] == C.HOLDS and row["ci_low"] > 0
    assert row["ci_high"] - row["ci_low"] < row["difference"]  # tight: the pairs' spread cancels

    # the same data resampled independently for the two methods: the interval spans zero
    stat_a, stat_b = C.auc_statistic(a_err, False), C.auc_statistic(b_err, False)
    own = np.random.default_rng(99).integers(0, PAIRS, size=(RESAMPLES, PAIRS))  # B's indices, not A's

    def unpaired(idx: np.ndarray) -> np.ndarray:
        return stat_a(idx) - stat_b(idx if len(idx) == 1 else own)  # row 0 alone: the point estimate

    _, low, high = C.paired_bootstrap(unpaired, PAIRS, RESAMPLES, [SEED])
    assert low < 0 < high


def test_a_method_that_could_not_run_is_not_run_and_shows_no_numbers(tmp_path):
    rng = np.random.default_rng(5)
    ours = evaluation(tmp_path, rpe_items(rng.uniform(0, 10, PAIRS)))
    missing = [
        C.Missing.parse("mvsec|superpoint|FireNet|MNN|no FireNet weights offline"),
        C.Missing.parse("mvsec|superpoint|E2VID+|MNN|no E2VID+ weights"),
    ]
    df = rows([ours], missing)
    firenet = one(df, method_b="FireNet")
    assert firenet["verdict"] == C.NOT_RUN and "no FireNet weights offline" in firenet["note"]
    for column in ("a", "b", "difference", "ci_low", "ci_high", "num_items"):
        assert pd.isna(firenet[column]), column
    e2vid = one(df, method_b="E2VID+")
    assert e2vid["verdict"] == C.NOT_RUN and pd.isna(e2vid["a"])
    assert e2vid["paper_a"] == 24.0 and e2vid["paper_b"] == 20.95  # the paper's values stay
    with pytest.raises(EinexusError, match="dataset"):
        C.Missing.parse("superpoint|FireNet|MNN|why")


def test_a_method_whose_every_pair_failed_is_not_measured_not_beaten(tmp_path):
    """count_failures false: Ours' AUC is over no pairs (NaN in its summary), so no claim on it is decided;
    counted as infinite errors, the same pairs are a measured 0 and the claim is tested."""
    rng = np.random.default_rng(11)
    errors = rng.uniform(0, 10, PAIRS)
    failed = ["too_few_matches"] * PAIRS
    for count_failures, expected in ((False, C.NOT_MEASURED), (True, C.CONTRADICTED)):
        ours = evaluation(tmp_path, rpe_items(errors, failed), count_failures=count_failures)
        e2vid = evaluation(tmp_path, rpe_items(errors), method="E2VID+", count_failures=count_failures)
        df = rows([ours, e2vid])
        row = one(df, claim=C.CLAIMS[0])
        assert row["verdict"] == expected and row["b"] == pytest.approx(auc20(errors))
        if count_failures:
            assert row["a"] == 0.0 and row["difference"] == pytest.approx(-auc20(errors))
            continue
        assert pd.isna(row["a"]) and row["num_items"] == PAIRS
        assert row["note"] == "Ours: every pair failed, so it is over no pairs"
        for column in ("difference", "ci_low", "ci_high"):
            assert pd.isna(row[column]), column
        md = C.markdown_claims(df, SEED, RESAMPLES, C.item_counts([ours, e2vid]))
        line = next(x for x in md.splitlines() if "Ours vs E2VID+" in x)
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[8] == "n/a" and cells[10] == "" and cells[13] == "**not measured**"
        assert "1 not measured" in md


def test_paper_values_and_a_missing_reference(tmp_path):
    rng = np.random.default_rng(6)
    evs = [
        evaluation(tmp_path, rpe_items(rng.uniform(0, 10, PAIRS)), extractor="silk"),
        evaluation(tmp_path, rpe_items(rng.uniform(0, 10, PAIRS)), extractor="silk", matcher="LG (f.s.)"),
        evaluation(tmp_path, rpe_items(rng.uniform(0, 10, PAIRS)), extractor="silk", method="HyperE2VID"),
        evaluation(tmp_path, rpe_items(rng.uniform(0, 10, 12)), dataset="ec", extractor="silk"),
        evaluation(
            tmp_path, rpe_items(rng.uniform(0, 10, 12)), dataset="ec", extractor="silk", method="E2VID+"
        ),
    ]
    df = rows(evs)
    assert df["claim"].tolist() == [C.CLAIMS[0], C.CLAIMS[0], C.CLAIMS[1]]
    assert df["dataset"].tolist() == ["MVSEC", "EC", "MVSEC"]
    mvsec = one(df, dataset="MVSEC", claim=C.CLAIMS[0])
    assert (mvsec["paper_a"], mvsec["paper_b"]) == (21.32, 11.27)
    ec = one(df, dataset="EC")  # the supplement's "E2VID" is E2VID+
    assert (ec["paper_a"], ec["paper_b"], ec["num_items"]) == (4.88, 4.57, 12)
    lg = one(df, claim=C.CLAIMS[1])
    assert (lg["method_a"], lg["method_b"], lg["matcher"]) == (
        "Ours / LG (f.s.)",
        "Ours / MNN",
        "LG (f.s.) vs MNN",
    )
    assert (lg["paper_a"], lg["paper_b"]) == (59.05, 21.32)

    refs = {name: None for name in C.REFERENCE_NAMES}
    bare = rows(evs, refs=refs)
    assert bare["paper_a"].isna().all() and bare["paper_b"].isna().all()
    pd.testing.assert_frame_equal(
        bare.drop(columns=["paper_a", "paper_b"]), df.drop(columns=["paper_a", "paper_b"])
    )
    md = C.markdown_claims(bare, SEED, RESAMPLES, C.item_counts(evs), ["rpe_mvsec", "rpe_ec"])
    assert "Paper tables not found: rpe_mvsec, rpe_ec" in md
    untested = next(x for x in md.splitlines() if x.startswith("Not tested here"))
    assert C.CLAIMS[0] not in untested and C.CLAIMS[1] not in untested  # these two have rows
    assert all(c in untested for c in C.CLAIMS[2:])  # RPE alone: no f.t., Teacher, ablation or Δt rows


def test_auc_is_the_summarys_under_either_failure_policy(tmp_path):
    rng = np.random.default_rng(7)
    errors = rng.uniform(0, 30, PAIRS)
    status = ["ok"] * (PAIRS - 10) + ["too_few_matches"] * 10
    for count_failures in (False, True):
        evs = [
            evaluation(tmp_path, rpe_items(errors, status), count_failures=count_failures),
            evaluation(
                tmp_path, rpe_items(errors[::-1].copy()), method="E2VID+", count_failures=count_failures
            ),
        ]
        row = one(rows(evs), claim=C.CLAIMS[0])
        assert row["a"] == pytest.approx(evs[0].summary.metrics["rpe_auc@20"])
        expected = 100 * error_auc(np.r_[errors[:-10], [np.inf] * 10], [20], count_failures)[0]
        assert row["a"] == pytest.approx(expected)


def test_items_that_disagree_with_their_summary_or_with_each_other_are_refused(tmp_path):
    rng = np.random.default_rng(8)
    errors = rng.uniform(0, 30, PAIRS)
    ours = evaluation(tmp_path, rpe_items(errors))
    tampered = C.Evaluation(ours.summary, rpe_items(errors * 0.5))
    e2vid = evaluation(tmp_path, rpe_items(errors), method="E2VID+")
    with pytest.raises(DataError, match="per-item rows give"):
        rows([tampered, e2vid])
    fewer = evaluation(tmp_path, rpe_items(errors[:-1]), method="E2VID+")
    with pytest.raises(DataError, match="same pairs or frames"):
        rows([ours, fewer])


# --- ablations and the temporal claim --------------------------------------------------------------------


def ours_similarity(folder, rep, dt, infer, losses="feats+score+desc", **values) -> C.Evaluation:
    items = similarity_items({k.replace("_at_", "@"): v for k, v in values.items()})
    return evaluation(
        folder,
        items,
        "similarity",
        matcher="",
        representation=rep,
        train_dt_ms=dt,
        infer_dt_ms=infer,
        losses=losses,
    )


def test_ablations_orient_lower_is_better_metrics_and_read_the_papers_tables(tmp_path):
    rng = np.random.default_rng(9)
    frame = rng.uniform(0, 1, FRAMES)  # frame difficulty, common to every student

    def student(rep: str, losses: str, repeatability: float, vdd: float, vda: float) -> C.Evaluation:
        values = {"repeatability_at_1": repeatability + 0.2 * frame, "vdd_at_1": vdd + frame}
        return ours_similarity(tmp_path, rep, 400, 400, losses, vda_at_1=vda + 20 * frame, **values)

    voxel = student("voxel", "feats+score+desc", 0.3, 0.5, 40)
    stack = student("stack", "feats+score+desc", 0.25, 0.6, 45)
    score = student("voxel", "score", 0.35, 0.5, 40)
    df = rows([voxel, stack, score])
    rep = df[df["claim"] == C.CLAIMS[4]]
    assert rep["metric"].tolist() == list(C.SIMILARITY_METRICS)
    assert (rep["method_a"] == "Voxel Grid").all() and (rep["method_b"] == "Event Stack").all()
    assert (rep["verdict"] == C.HOLDS).all()  # higher repeatability, lower VDD and VDA: all favour A
    vda = one(rep, metric="vda@1")
    assert vda["difference"] == pytest.approx(5.0) and vda["a"] < vda["b"]
    assert (vda["paper_a"], vda["paper_b"]) == (42.938, 43.804)
    loss = df[df["claim"] == C.CLAIMS[5]]
    assert (loss["method_a"] == "feats+score+desc").all() and (loss["method_b"] == "score").all()
    assert one(loss, metric="repeatability@1")["verdict"] == C.CONTRADICTED
    assert one(loss, metric="vdd@1")["verdict"] == C.NOISE  # identical on every frame
    assert (one(loss, metric="vdd@1")["paper_a"], one(loss, metric="vdd@1")["paper_b"]) == (0.724, 1.41)
    assert one(loss, metric="vdd@1")["setting"] == "Voxel Grid, Δt 400 ms"


def test_temporal_claim_compares_the_trained_window_with_the_best_other(tmp_path):
    rng = np.random.default_rng(10)
    frame = rng.uniform(0, 1, FRAMES)
    evs = [
        # trained at 400 ms: best at 400 on both metrics
        ours_similarity(
            tmp_path, "voxel", 400, 400, repeatability_at_1=0.4 + 0.1 * frame, vda_at_1=40 + 9 * frame
        ),
        ours_similarity(
            tmp_path, "voxel", 400, 200, repeatability_at_1=0.3 + 0.1 * frame, vda_at_1=45 + 9 * frame
        ),
        ours_similarity(
            tmp_path, "voxel", 400, 800, repeatability_at_1=0.35 + 0.1 * frame, vda_at_1=44 + 9 * frame
        ),
        # trained at 200 ms: 400 ms windows are better
        ours_similarity(
            tmp_path, "voxel", 200, 200, repeatability_at_1=0.3 + 0.1 * frame, vda_at_1=45 + 9 * frame
        ),
        ours_similarity(
            tmp_path, "voxel", 200, 400, repeatability_at_1=0.4 + 0.1 * frame, vda_at_1=41 + 9 * frame
        ),
        # trained at 100 ms, never evaluated at 100 ms
        ours_similarity(tmp_path, "voxel", 100, 200, repeatability_at_1=0.3 + 0.1 * frame),
        ours_similarity(tmp_path, "voxel", 100, 400, repeatability_at_1=0.3 + 0.1 * frame),
    ]
    df = rows(evs)
    temporal = df[df["claim"] == C.CLAIMS[6]]
    assert len(temporal) == 6 and set(temporal["metric"]) == set(C.TEMPORAL_METRICS)
    held = one(temporal, setting="trained Δt 400 ms, Voxel Grid, feats+score+desc", metric="repeatability@1")
    assert held["verdict"] == C.HOLDS and held["method_b"] == "best other Δt: 800 ms"
    assert held["b"] == pytest.approx(0.35 + 0.1 * frame.mean()) and held["difference"] == pytest.approx(0.05)
    assert (held["paper_a"], held["paper_b"]) == (0.178, 0.173)  # the paper's best of 200 and 800 ms is 200's
    vda = one(temporal, setting="trained Δt 400 ms, Voxel Grid, feats+score+desc", metric="vda@1")
    assert vda["verdict"] == C.HOLDS and vda["method_b"] == "best other Δt: 800 ms"
    assert vda["paper_b"] == 44.2931
    worse = one(temporal, setting="trained Δt 200 ms, Voxel Grid, feats+score+desc", metric="vda@1")
    assert worse["verdict"] == C.CONTRADICTED and worse["difference"] == pytest.approx(-4.0)
    absent = one(
        temporal, setting="trained Δt 100 ms, Voxel Grid, feats+score+desc", metric="repeatability@1"
    )
    assert absent["verdict"] == C.NOT_RUN and "200 ms, 400 ms" in absent["note"] and pd.isna(absent["a"])


# --- the step and the command ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    import mlflow

    from einexus import tracking

    root = tmp_path_factory.mktemp("mlflow")
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
        mp.chdir(root)
        yield tracking.init_tracking(root / "artifacts", stages=("evaluate", "tables"))
    mlflow.set_tracking_uri(previous)


def recorded(folder: Path, store: dict, items: pd.DataFrame, task: str = "rpe", **meta) -> Path:
    """An evaluation whose summary's numbers an MLflow run of the 'evaluate' experiment logged."""
    import mlflow

    from einexus.tracking import metric_key, tracking_uri

    client = mlflow.MlflowClient(tracking_uri=tracking_uri())
    run_id = client.create_run(store["evaluate"]).info.run_id
    path, summary = write_evaluation(folder, items, task, run_id=run_id, **meta)
    now = int(time.time() * 1000)
    metrics = [mlflow.entities.Metric(metric_key(k), v, now, 0) for k, v in summary_metrics(summary).items()]
    client.log_batch(run_id, metrics=metrics)
    client.set_terminated(run_id, "FINISHED")
    return path


def test_the_command_writes_csv_markdown_runs_and_a_finished_run(store, tmp_path):
    import mlflow

    from einexus.cli import run
    from einexus.tracking import tracking_uri

    rng = np.random.default_rng(11)
    items = [
        recorded(tmp_path, store, rpe_items(rng.uniform(0, 5, PAIRS))),
        recorded(tmp_path, store, rpe_items(rng.uniform(10, 40, PAIRS)), method="E2VID+"),
    ]
    out = tmp_path / "results"
    params = '{"seed": 3, "claims": {"bootstrap": 500}, "einexus_version": "0"}'
    argv = ["claims", "--params", params, "--items", *map(str, items), "--out", str(out / "claims.csv"),
            "--markdown", str(out / "claims.md"), "--runs", str(out / "claims.runs.csv"),
            "--run-id", str(out / "claims.csv.run_id"),
            "--not-run", "mvsec|superpoint|FireNet|MNN|no FireNet weights offline"]  # fmt: skip
    assert run(argv) == 0
    df = pd.read_csv(out / "claims.csv")
    assert list(df.columns) == C.COLUMNS
    assert df["verdict"].tolist() == [C.HOLDS, C.NOT_RUN]
    md = (out / "claims.md").read_text()
    assert md.startswith("# The paper's claims") and "500 resamples" in md and "seed 3" in md
    assert f"{PAIRS} MVSEC-RPE pairs" in md and "| **holds** |" in md and "| **not run** |" in md
    assert "no FireNet weights offline" in md
    runs = pd.read_csv(out / "claims.runs.csv", keep_default_na=False)
    summaries = [read_summary(p.with_name(p.stem + ".summary.csv")) for p in items]
    assert runs["run_id_a"].tolist() == [summaries[0].run_id] * 2  # Ours ran, against FireNet too
    assert runs["run_id_b"].tolist() == [summaries[1].run_id, ""]
    run_id = (out / "claims.csv.run_id").read_text().strip()
    got = mlflow.MlflowClient(tracking_uri=tracking_uri()).get_run(run_id)
    assert got.info.status == "FINISHED" and got.info.experiment_id == store["tables"]
    assert got.data.metrics["num_claims"] == 2 and got.data.metrics["num_holds"] == 1
    assert got.data.metrics["num_not_run"] == 1 and got.data.params["claims.bootstrap"] == "500"

    again = tmp_path / "again"
    argv2 = [a.replace(str(out), str(again)) for a in argv]
    assert run(argv2) == 0
    assert (again / "claims.csv").read_bytes() == (out / "claims.csv").read_bytes()
    assert (again / "claims.md").read_bytes() == (out / "claims.md").read_bytes()


def test_the_command_refuses_an_unrecorded_summary_and_writes_nothing(store, tmp_path, capsys):
    from einexus.cli import run

    rng = np.random.default_rng(12)
    path, _ = write_evaluation(tmp_path, rpe_items(rng.uniform(0, 5, PAIRS)), "rpe", run_id="0" * 32)
    out = tmp_path / "results"
    argv = ["claims", "--params", '{"seed": 0, "claims": {"bootstrap": 100}}', "--items", str(path),
            "--out", str(out / "claims.csv"), "--markdown", str(out / "claims.md"),
            "--runs", str(out / "claims.runs.csv"), "--run-id", str(out / "claims.csv.run_id")]  # fmt: skip
    assert run(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "summary.csv" in err
    assert not (out / "claims.csv").exists() and not (out / "claims.csv.run_id").exists()
