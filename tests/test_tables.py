"""Tables and Fig. 6 from evaluation summaries whose runs live in a throw-away MLflow store.

Every summary here names a run created in that store, with the summary's numbers logged as metrics, so the
tables step's cross-check (run exists, FINISHED, same numbers) is exercised for real.
"""

from __future__ import annotations

import csv
import itertools
import math
import time
import uuid
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest

from einexus import tracking
from einexus.errors import DataError, EinexusError
from einexus.report import reference
from einexus.report.figure_temporal import plot_temporal
from einexus.report.summaries import (
    BASE_COLUMNS,
    TASK_METRICS,
    load_summaries,
    read_summary,
)
from einexus.report.tables import NotRun, build_table, format_number, markdown_document, trained_below_mnn
from einexus.steps.tables import figure_temporal_step, table_step
from einexus.tracking import metric_key

SHARED_REFERENCE = Path(__file__).resolve().parents[1].parent / "shared" / "reference"
PARAMS = {"seed": 0, "einexus_version": "0.1.0"}
_serial = itertools.count()


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """MLFLOW_TRACKING_URI -> a fresh sqlite file with the 'evaluate' and 'tables' experiments."""
    root = tmp_path_factory.mktemp("mlflow")
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
        mp.chdir(root)
        ids = tracking.init_tracking(root / "artifacts", stages=("evaluate", "tables"))
        yield ids
    mlflow.set_tracking_uri(previous)


def client() -> mlflow.MlflowClient:
    return mlflow.MlflowClient(tracking_uri=tracking.tracking_uri())


def make_summary(
    folder: Path,
    store: dict,
    *,
    dataset: str = "mvsec",
    task: str = "rpe",
    extractor: str = "superpoint",
    method: str = "Ours",
    matcher: str = "MNN",
    representation: str = "voxel",
    train_dt_ms: float | None = None,
    infer_dt_ms: float | None = None,
    losses: str = "feats+score+desc",
    status: str = "FINISHED",
    log_overrides: dict[str, float] | None = None,
    log_factors: dict[str, float] | None = None,
    unlogged: tuple[str, ...] = (),
    drop: tuple[str, ...] = (),
    run_id: str | None = None,
    extra_rows: int = 0,
    cell_overrides: dict[str, str] | None = None,
) -> tuple[Path, dict[str, float]]:
    """A one-row summary and (unless ``run_id`` is given) its evaluation run; returns (path, numbers)."""
    k = next(_serial)
    rng = np.random.default_rng(k)
    metrics = {m: float(rng.uniform(0.01, 0.99)) for m in TASK_METRICS[task]}
    counts = {"num_items": 600, "num_ok": 590 - k % 5}
    numbers = {**counts, **metrics}
    if run_id is None:
        c = client()
        run = c.create_run(store["evaluate"], run_name=f"eval{k}")
        run_id = run.info.run_id
        logged = {**numbers, **(log_overrides or {})}
        for name, factor in (log_factors or {}).items():
            logged[name] *= factor
        now = int(time.time() * 1000)
        batch = [
            mlflow.entities.Metric(metric_key(name), value, now, 0)
            for name, value in logged.items()
            if name not in unlogged
        ]
        c.log_batch(run_id, metrics=batch)
        if status != "RUNNING":
            c.set_terminated(run_id, status)
    student = "lfd-trained seed 0" if method == "Ours" else ""
    row = {
        "dataset": dataset,
        "task": task,
        "extractor": extractor,
        "method": method,
        "matcher": matcher if task == "rpe" else "",
        "representation": representation,
        "train_dt_ms": "" if train_dt_ms is None else repr(train_dt_ms),
        "infer_dt_ms": "" if infer_dt_ms is None else repr(infer_dt_ms),
        "losses": losses,
        "teacher_source": f"official {extractor}",
        "student_source": student,
        "matcher_source": "",
        "run_id": run_id,
        **{name: repr(v) for name, v in numbers.items()},
        "failures": f"too_few_matches:{7 + k % 5};no_keypoints:3",
        "count_failures": "False",
        **(cell_overrides or {}),
    }
    columns = [c for c in (*BASE_COLUMNS, *TASK_METRICS[task]) if c not in drop]
    path = folder / f"summary_{k}.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for _ in range(1 + extra_rows):
            w.writerow([row[c] for c in columns])
    return path, numbers


def one_line(err: pytest.ExceptionInfo, path: Path) -> str:
    text = str(err.value)
    assert "\n" not in text and text.startswith(str(path)), text
    return text


# --- the reference copy --------------------------------------------------------------------------------


def test_reference_copy_equals_shared_byte_for_byte():
    if not SHARED_REFERENCE.is_dir():
        pytest.skip(f"{SHARED_REFERENCE} is not present (../shared is beside the checkout in CI)")
    shipped = Path(reference.__file__).resolve().parents[1] / "reference"
    originals = sorted(SHARED_REFERENCE.glob("*.csv"))
    assert originals, "no CSVs in the shared reference folder"
    for original in [*originals, SHARED_REFERENCE / "README.md"]:
        copy = shipped / original.name
        assert copy.is_file(), f"{original.name} is not copied into einexus/reference"
        assert copy.read_bytes() == original.read_bytes(), f"{original.name} differs from the paper's copy"


def test_load_reference_by_name():
    rpe = reference.load_reference("rpe_mvsec")
    assert list(rpe.columns[:4]) == ["extractor", "modality", "method", "matcher"]
    row = rpe[(rpe["extractor"] == "SuperPoint") & (rpe["method"] == "Ours") & (rpe["matcher"] == "MNN")]
    assert row["rpe_auc@20"].tolist() == [24.0]
    assert reference.load_reference("temporal").equals(reference.load_reference("figure_temporal"))
    assert {"similarity", "representation", "loss_ablation", "temporal"} <= set(reference.reference_names())
    with pytest.raises(EinexusError, match="no paper table named 'nonsense'"):
        reference.load_reference("nonsense")


def test_metric_key_has_no_at_sign():
    assert metric_key("rpe_auc@5") == "rpe_auc_at_5"
    assert metric_key("mr") == "mr"
    keys = [metric_key(m) for ms in TASK_METRICS.values() for m in ms]
    assert all("@" not in k for k in keys) and len(set(keys)) == len(keys)


# --- tables --------------------------------------------------------------------------------------------


def test_rpe_mvsec_step_rows_paper_values_markdown_and_run(store, tmp_path):
    specs = [
        ("disk", "Image-Image", "MNN"),
        ("superpoint", "Ours", "MNN"),
        ("silk", "Image-Image", "MNN"),
        ("superpoint", "Teacher on events", "MNN"),
        ("superpoint", "Image-Image", "LG (f.t.)"),
        ("superpoint", "NewRecon", "MNN"),  # a baseline the code has never heard of
        ("superpoint", "E2VID+", "LG (f.s.)"),
        ("superpoint", "Image-Image", "MNN"),
    ]
    made = {s: make_summary(tmp_path, store, extractor=s[0], method=s[1], matcher=s[2]) for s in specs}
    out_csv, out_md, out_runs, rid = (
        tmp_path / "t" / "rpe_mvsec.csv",
        tmp_path / "t" / "rpe_mvsec.md",
        tmp_path / "t" / "rpe_mvsec.runs.csv",
        tmp_path / "t.id",
    )
    table_step(PARAMS, "rpe_mvsec", [p for p, _ in made.values()], out_csv, out_md, out_runs, rid)

    df = pd.read_csv(out_csv, keep_default_na=False, na_values=[""])
    order = list(zip(df["extractor"], df["method"], df["matcher"], strict=True))
    assert order == [
        ("SuperPoint", "Image-Image", "MNN"),
        ("SuperPoint", "Image-Image", "LG (f.t.)"),
        ("SuperPoint", "E2VID+", "LG (f.s.)"),
        ("SuperPoint", "NewRecon", "MNN"),
        ("SuperPoint", "Teacher on events", "MNN"),
        ("SuperPoint", "Ours", "MNN"),
        ("SiLK", "Image-Image", "MNN"),
        ("DISK", "Image-Image", "MNN"),
    ]
    metrics = TASK_METRICS["rpe"]
    assert list(df.columns) == [
        "extractor",
        "modality",
        "method",
        "matcher",
        "weights",
        "num_pairs",
        "failures",
        *[c for m in metrics for c in (m, f"{m}_paper")],
    ]
    runs = pd.read_csv(out_runs)  # the row's run ids sit beside the table, so that it is byte-reproducible
    assert list(runs.columns) == ["extractor", "method", "matcher", "run_id"]
    assert list(zip(runs["extractor"], runs["method"], runs["matcher"], strict=True)) == order
    assert df["modality"].tolist() == ["intra"] * 4 + ["inter"] * 2 + ["intra"] * 2
    by = {key: df.iloc[i] for i, key in enumerate(order)}
    paper = reference.load_reference("rpe_mvsec").set_index(["extractor", "method", "matcher"])
    for (ext, method, matcher), (path, numbers) in made.items():
        shown = ({"superpoint": "SuperPoint", "silk": "SiLK", "disk": "DISK"}[ext], method, matcher)
        row = by[shown]
        assert runs["run_id"].iloc[order.index(shown)] == read_summary(path).run_id
        assert row["num_pairs"] == 600 and row["failures"] == 600 - numbers["num_ok"]
        for m in metrics:
            assert row[m] == numbers[m]  # the CSV keeps every digit
            if shown in paper.index:
                assert row[f"{m}_paper"] == paper.loc[shown, m]
            else:
                assert math.isnan(row[f"{m}_paper"])
    assert by[("SuperPoint", "Ours", "MNN")]["rpe_auc@20_paper"] == 24.0
    assert by[("SuperPoint", "Image-Image", "LG (f.t.)")]["rpe_auc@5_paper"] == 17.8
    assert by[("SiLK", "Image-Image", "MNN")]["rpe_ratio@5_paper"] == 0.121
    assert (
        by[("SuperPoint", "Ours", "MNN")]["weights"]
        == "teacher: official superpoint, student: lfd-trained seed 0"
    )
    assert by[("DISK", "Image-Image", "MNN")]["weights"] == "official disk"

    md = out_md.read_text()
    lines = md.splitlines()
    assert lines[0].startswith("# Table 2")
    assert "AUCs are percentages" in md and "official superpoint" in md and "`count_failures` = False" in md
    ours = next(line for line in lines if "| Ours |" in line)
    v = made[("superpoint", "Ours", "MNN")][1]["rpe_auc@20"]
    assert f"| {format_number(v)} (24) |" in ours
    disk = next(line for line in lines if line.startswith("| DISK"))
    assert "(" not in disk.replace("(f.", "")  # no paper value anywhere in that row
    assert "rpe_auc@20_paper" not in md and "`rpe_mvsec.runs.csv`" in md and "run_id" not in md

    run_id = rid.read_text().strip()
    run = client().get_run(run_id)
    assert run.info.status == "FINISHED" and run.info.experiment_id == store["tables"]
    assert run.data.metrics["num_rows"] == 8 and run.data.metrics["num_paper_rows"] == 5
    artifacts = sorted(a.path for a in client().list_artifacts(run_id))
    assert artifacts == ["rpe_mvsec.csv", "rpe_mvsec.md", "rpe_mvsec.runs.csv"]


def test_the_markdown_names_the_lightglues_trained_here_that_end_below_mnn():
    """Only trained rows (f.s., f.t.) are compared, each with MNN of its own extractor and method; a
    released matcher, a row that did not run and a row without an MNN beside it are left alone."""
    rows = [
        ("SuperPoint", "Image-Image", "MNN", 6.5),
        ("SuperPoint", "Image-Image", "LG (f.s.)", 12.5),
        ("SuperPoint", "Ours", "MNN", 2.57),
        ("SuperPoint", "Ours", "LG (f.s.)", 0.92),
        ("SuperPoint", "Ours", "LG (f.t.)", math.nan),
        ("DISK", "Image-Image", "MNN", 26.35),
        ("DISK", "Image-Image", "LG (released)", 21.67),
        ("DISK", "E2VID+", "LG (f.t.)", 3.0),
    ]
    df = pd.DataFrame(rows, columns=["extractor", "method", "matcher", "rpe_auc@20"])
    note = trained_below_mnn(df)
    assert "SuperPoint Ours LG (f.s.) 0.92 (MNN 2.57)" in note
    assert "Image-Image LG" not in note and "E2VID+" not in note and "f.t.)" not in note
    assert trained_below_mnn(df.iloc[:2]) == ""


def test_the_released_lightglue_row_sits_before_the_fine_tuning_and_has_no_paper_value(store, tmp_path):
    matchers = ("LG (f.t.)", "LG (released)", "MNN", "LG (f.s.)")
    paths = [
        make_summary(tmp_path, store, extractor="superpoint", method="Image-Image", matcher=m)[0]
        for m in matchers
    ]
    df = build_table("rpe_mvsec", load_summaries(paths))
    assert df["matcher"].tolist() == ["MNN", "LG (f.s.)", "LG (released)", "LG (f.t.)"]
    paper = df.set_index("matcher")["rpe_auc@20_paper"]
    assert math.isnan(paper["LG (released)"]) and paper[["MNN", "LG (f.s.)", "LG (f.t.)"]].notna().all()


def test_a_row_that_could_not_run_says_why_and_has_no_numbers(store, tmp_path):
    path, _ = make_summary(tmp_path, store, extractor="superpoint", method="Image-Image", matcher="MNN")
    out_csv, out_md, out_runs = tmp_path / "t.csv", tmp_path / "t.md", tmp_path / "t.runs.csv"
    reason = "no official SuperPoint LightGlue offline"
    table_step(
        PARAMS,
        "rpe_mvsec",
        [path],
        out_csv,
        out_md,
        out_runs,
        tmp_path / "t.id",
        (f"superpoint|Image-Image|LG (f.t.)|{reason}",),
    )
    df = pd.read_csv(out_csv, keep_default_na=False, na_values=[""])
    row = df.iloc[1]
    assert (row["extractor"], row["method"], row["matcher"]) == ("SuperPoint", "Image-Image", "LG (f.t.)")
    assert row["weights"] == f"not run: {reason}" and math.isnan(row["rpe_auc@20"])
    assert row["rpe_auc@20_paper"] == 68.85 and pd.isna(row["num_pairs"])
    assert pd.isna(pd.read_csv(out_runs)["run_id"].iloc[1])
    assert f"not run: {reason}" in out_md.read_text()
    with pytest.raises(EinexusError, match="expected 'extractor|method|matcher|reason'"):
        table_step(PARAMS, "rpe_mvsec", [path], out_csv, out_md, out_runs, tmp_path / "t.id", ("nonsense",))
    with pytest.raises(EinexusError, match="takes no not-run rows"):
        build_table("similarity", [], (NotRun.parse(f"disk|Ours|MNN|{reason}"),))


def test_similarity_table(store, tmp_path):
    specs = [("disk", "Ours"), ("superpoint", "Ours"), ("silk", "HyperE2VID"), ("superpoint", "E2VID+")]
    made = [make_summary(tmp_path, store, task="similarity", extractor=e, method=m) for e, m in specs]
    df = build_table("similarity", load_summaries([p for p, _ in made], task="similarity"))
    assert list(zip(df["extractor"], df["method"], strict=True)) == [
        ("SuperPoint", "E2VID+"),
        ("SuperPoint", "Ours"),
        ("SiLK", "HyperE2VID"),
        ("DISK", "Ours"),
    ]
    assert df.columns[:6].tolist() == ["extractor", "method", "modality", "weights", "num_frames", "failures"]
    assert df["repeatability@1_paper"].tolist()[:3] == [0.141, 0.178, 0.098]
    assert df["vda@3_paper"].tolist()[:3] == [57.605, 45.843, 75.137]
    assert math.isnan(df["vdd@1_paper"].iloc[3])
    assert "mma@1" in df and "he_auc@10" in df and "mma@1_paper" not in df and "he_auc@10_paper" not in df
    assert df["he_auc@10"].iloc[1] == made[1][1]["he_auc@10"]
    md = markdown_document("Table 1", df, "mvsec")
    assert f"| {format_number(made[1][1]['vda@1'])} (42.938) |" in md


def test_ec_rpe_table_has_the_papers_table_3_and_its_not_run_rows(store, tmp_path):
    specs = [("silk", "Ours"), ("superpoint", "E2VID+"), ("superpoint", "Image-Image")]
    made = [make_summary(tmp_path, store, dataset="ec", extractor=e, method=m) for e, m in specs]
    missing = (NotRun.parse("silk|FireNet|MNN|no FireNet weights offline"),)
    df = build_table("rpe_ec", load_summaries([p for p, _ in made], task="rpe"), missing)
    assert list(zip(df["extractor"], df["method"], strict=True)) == [
        ("SuperPoint", "Image-Image"),
        ("SuperPoint", "E2VID+"),
        ("SiLK", "FireNet"),  # a row not run takes its place among the baselines, not at the end
        ("SiLK", "Ours"),
    ]
    paper = df["rpe_auc@20_paper"].tolist()
    assert paper[:2] + paper[3:] == [15.56, 8.89, 4.88]  # Table 3, not Table 2
    assert df["rpe_auc@20"].iloc[3] == made[0][1]["rpe_auc@20"]
    assert df["weights"].iloc[2].startswith("not run:") and math.isnan(df["rpe_auc@20"].iloc[2])


def md_row(md: str, *lead: str) -> list[str]:
    """The cells of the one Markdown table row that starts with the cells ``lead``."""
    rows = [
        [c.strip() for c in line.strip("| ").split(" | ")] for line in md.splitlines() if line[:2] == "| "
    ]
    hits = [r for r in rows if r[: len(lead)] == list(lead)]
    assert len(hits) == 1, (lead, hits)
    return hits[0]


def step_outputs(tmp_path: Path, name: str) -> tuple[Path, Path, Path, Path]:
    """A table step's CSV, Markdown, runs CSV and run-id file, in a folder of their own."""
    folder = tmp_path / name
    return folder / "t.csv", folder / "t.md", folder / "t.runs.csv", folder / "t.id"


def test_an_auc_over_no_successful_pair_reads_n_a_and_is_empty_in_the_csv(store, tmp_path):
    """count_failures false and every pair failed: the AUCs and the inlier ratio are over no pairs (empty in
    the summary, never logged); the table keeps them empty, the Markdown says n/a, the failures stay."""
    over_none = ("rpe_inlier", "rpe_auc@5", "rpe_auc@10", "rpe_auc@20")
    failed = {
        "cell_overrides": {"num_ok": "0", "failures": "too_few_matches:600", **dict.fromkeys(over_none, "")},
        "log_overrides": {"num_ok": 0},
        "unlogged": over_none,
    }
    paths = [
        make_summary(tmp_path, store, extractor="superpoint", **failed)[0],
        make_summary(tmp_path, store, extractor="disk", **failed)[0],  # a row the paper does not have
        make_summary(tmp_path, store, extractor="superpoint", method="Image-Image")[0],
    ]
    out_csv, out_md, out_runs, rid = step_outputs(tmp_path, "none_ok")
    table_step(PARAMS, "rpe_mvsec", paths, out_csv, out_md, out_runs, rid)
    df = pd.read_csv(out_csv, keep_default_na=False, na_values=[""]).set_index(["extractor", "method"])
    for ext in ("SuperPoint", "DISK"):
        row = df.loc[(ext, "Ours")]
        assert row["failures"] == 600 and row["num_pairs"] == 600
        assert all(math.isnan(row[m]) for m in over_none) and row["rpe_ratio@20"] >= 0
    assert df.loc[("SuperPoint", "Image-Image"), list(over_none)].notna().all()
    md = out_md.read_text()
    columns = md_row(md, "extractor")
    ours = dict(zip(columns, md_row(md, "SuperPoint", "inter", "Ours"), strict=True))
    assert ours["rpe_auc@20"] == "n/a (24)" and ours["rpe_inlier"] == "n/a (0.227)"
    assert ours["failures"] == "600"
    disk = dict(zip(columns, md_row(md, "DISK", "inter", "Ours"), strict=True))
    assert disk["rpe_auc@20"] == "n/a" and disk["rpe_auc@5"] == "n/a" and disk["failures"] == "600"
    assert "`n/a`: no measurement, not a zero" in md


def test_rows_keep_the_tables_order_and_name_their_weights_in_one_numbered_list(store, tmp_path):
    """A row that could not run sits where its extractor, method and matcher put it (SuperPoint's f.t. rows
    before DISK's), and every distinct weights string is written once, under the table, as a footnote."""
    specs = [
        ("disk", "Ours", "LG (f.t.)"),
        ("disk", "Image-Image", "MNN"),
        ("superpoint", "Ours", "MNN"),
        ("superpoint", "Image-Image", "MNN"),
    ]
    paths = [make_summary(tmp_path, store, extractor=e, method=m, matcher=k)[0] for e, m, k in specs]
    reason = "no official superpoint LightGlue offline"
    missing = tuple(f"superpoint|{m}|LG (f.t.)|{reason}" for m in ("Ours", "Image-Image"))
    out_csv, out_md, out_runs, rid = step_outputs(tmp_path, "order")
    table_step(PARAMS, "rpe_mvsec", paths, out_csv, out_md, out_runs, rid, missing)
    df = pd.read_csv(out_csv, keep_default_na=False, na_values=[""])
    order = [
        ("SuperPoint", "Image-Image", "MNN"),
        ("SuperPoint", "Image-Image", "LG (f.t.)"),
        ("SuperPoint", "Ours", "MNN"),
        ("SuperPoint", "Ours", "LG (f.t.)"),
        ("DISK", "Image-Image", "MNN"),
        ("DISK", "Ours", "LG (f.t.)"),
    ]
    assert list(zip(df["extractor"], df["method"], df["matcher"], strict=True)) == order
    runs = pd.read_csv(out_runs)
    assert list(zip(runs["extractor"], runs["method"], runs["matcher"], strict=True)) == order
    md = out_md.read_text()
    body = [
        line.strip("| ").split(" | ") for line in md.splitlines() if line.startswith(("| Super", "| DISK"))
    ]
    assert [(r[0], r[2], r[3]) for r in body] == order
    assert [r[4] for r in body] == ["[1]", "not run [2]", "[3]", "not run [2]", "[4]", "[5]"]
    notes = md.split("\nWeights:\n\n", 1)[1].splitlines()
    assert notes == [
        "1. official superpoint",
        f"2. not run: {reason}",
        "3. teacher: official superpoint, student: lfd-trained seed 0",
        "4. official disk",
        "5. teacher: official disk, student: lfd-trained seed 0",
    ]
    preamble = md.split("\n| ", 1)[0]
    assert "official superpoint" not in preamble and "lfd-trained" not in preamble
    assert md.count("teacher: official superpoint, student: lfd-trained seed 0") == 1
    assert df["weights"].iloc[2] == "teacher: official superpoint, student: lfd-trained seed 0"  # CSV: all


def test_similarity_rows_say_what_their_failures_are(store, tmp_path):
    """A frame that failed at matching or homography still has its repeatability: each row names its failed
    frames' statuses, and the Markdown says which metrics include them."""
    paths = [
        make_summary(tmp_path, store, task="similarity", cell_overrides={"failures": "too_few_matches:4"})[0],
        make_summary(tmp_path, store, task="similarity", method="E2VID+")[0],
    ]
    out_csv, out_md, out_runs, rid = step_outputs(tmp_path, "similarity")
    table_step(PARAMS, "similarity", paths, out_csv, out_md, out_runs, rid)
    df = pd.read_csv(out_csv, keep_default_na=False)
    assert df.columns[4:7].tolist() == ["num_frames", "failures", "failure_kinds"]
    assert df.set_index("method").loc["Ours", "failure_kinds"] == "too_few_matches:4"
    assert df.set_index("method").loc["E2VID+", "failure_kinds"].startswith("too_few_matches:")
    md = out_md.read_text()
    assert "A failed frame (`failures`; by status in `failure_kinds`) is one without a homography" in md
    assert "a frame that failed only at matching or homography still counts in them" in md
    rpe_md = step_outputs(tmp_path, "rpe")
    table_step(PARAMS, "rpe_mvsec", [make_summary(tmp_path, store)[0]], *rpe_md)
    assert "failure_kinds" not in rpe_md[1].read_text() and "A failed frame" not in rpe_md[1].read_text()


def test_ec_mma_he_table_reads_the_supplements_e2vid_row_as_e2vid_plus(store, tmp_path):
    specs = [("superpoint", "Ours"), ("superpoint", "E2VID+"), ("silk", "HyperE2VID")]
    made = [
        make_summary(tmp_path, store, dataset="ec", task="similarity", extractor=e, method=m)
        for e, m in specs
    ]
    df = build_table("mma_he_ec", load_summaries([p for p, _ in made], task="similarity"))
    assert list(zip(df["extractor"], df["method"], strict=True)) == [
        ("SuperPoint", "E2VID+"),
        ("SuperPoint", "Ours"),
        ("SiLK", "HyperE2VID"),
    ]
    assert df["mma@3_paper"].tolist() == [0.571, 0.66, 0.217]
    assert df["he_auc@10_paper"].tolist() == [64.55, 67.77, 51.89]
    assert "repeatability@1" not in df and df["mr"].iloc[1] == made[0][1]["mr"]


@pytest.mark.parametrize(
    "table, task", [("rpe_ec", "rpe"), ("rpe_mvsec", "rpe"), ("mma_he_ec", "similarity")]
)
def test_a_table_refuses_the_other_datasets_summaries(store, tmp_path, table, task):
    other = "mvsec" if table.endswith("_ec") else "ec"
    path, _ = make_summary(tmp_path, store, dataset=other, task=task)
    with pytest.raises(DataError) as err:
        build_table(table, load_summaries([path], task=task))
    assert f"dataset is '{other}'" in one_line(err, path)


def test_representation_table(store, tmp_path):
    made = {
        rep: make_summary(tmp_path, store, task="similarity", method="Ours", representation=rep)
        for rep in ("voxel", "time_surface", "stack")
    }
    made["E2VID+"] = make_summary(tmp_path, store, task="similarity", method="E2VID+", representation="")
    made["silk"] = make_summary(tmp_path, store, task="similarity", extractor="silk", representation="stack")
    df = build_table("representation", load_summaries([p for p, _ in made.values()]))
    assert df["representation"].tolist() == [
        "E2VID+",
        "Event Stack",
        "Time Surface",
        "Voxel Grid",
        "Event Stack",
    ]
    assert df["repeatability@1_paper"].tolist()[:4] == [0.141, 0.155, 0.15, 0.178]
    assert df["vda@1_paper"].tolist()[:4] == [55.725, 43.804, 45.302, 42.938]
    assert math.isnan(df["vdd@1_paper"].iloc[4])  # the paper's Table 4 is SuperPoint only
    assert df["vdd@1"].iloc[3] == made["voxel"][1]["vdd@1"]


def test_loss_ablation_table(store, tmp_path):
    made = {
        losses: make_summary(tmp_path, store, task="similarity", losses=losses)
        for losses in ("feats+score+desc", "desc", "score+desc", "score", "feats")
    }
    df = build_table("loss_ablation", load_summaries([p for p, _ in made.values()]))
    flags = list(zip(df["l_feats"], df["l_score"], df["l_desc"], strict=True))
    assert flags == [(0, 1, 0), (0, 0, 1), (1, 0, 0), (0, 1, 1), (1, 1, 1)]
    assert df["vdd@1_paper"].tolist()[:2] == [1.41, 0.766]
    assert math.isnan(df["vdd@1_paper"].iloc[2])  # feats alone: not in the paper
    assert df["vda@1_paper"].tolist()[3:] == [44.93, 42.94]
    assert df["repeatability@1"].iloc[0] == made["score"][1]["repeatability@1"]
    bad, _ = make_summary(tmp_path, store, task="similarity", losses="score+colour")
    with pytest.raises(DataError) as err:
        build_table("loss_ablation", load_summaries([bad]))
    assert "unknown loss term 'colour'" in one_line(err, bad)


# --- refusals ------------------------------------------------------------------------------------------


REFUSALS = {
    "run missing": ({"run_id": uuid.uuid4().hex}, "is not in the MLflow store"),
    "run failed": ({"status": "FAILED"}, "is FAILED, not FINISHED"),
    "run still running": ({"status": "RUNNING"}, "is RUNNING, not FINISHED"),
    "metric differs": (
        {"log_overrides": {"rpe_auc@10": 0.5}},
        "'rpe_auc@10' = .* logged 'rpe_auc_at_10' = 0.5",
    ),
    "count differs": ({"log_overrides": {"num_ok": 99}}, "logged 'num_ok' = 99"),
    "metric not logged": ({"unlogged": ("rpe_ratio@20",)}, "logged no metric 'rpe_ratio_at_20'"),
    "missing column": ({"drop": ("rpe_auc@5",)}, "lacks column 'rpe_auc@5'"),
    "missing base column": ({"drop": ("run_id", "num_ok")}, "missing columns 'run_id', 'num_ok'"),
    "two rows": ({"extra_rows": 1}, "expected one data row, found 2"),
    "not a number": ({"cell_overrides": {"rpe_inlier": "high"}}, "column 'rpe_inlier' is not a number"),
    "unknown extractor": ({"cell_overrides": {"extractor": "sift"}}, "unknown extractor 'sift'"),
    "unknown task": ({"cell_overrides": {"task": "flow"}}, "unknown task 'flow'"),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_bad_summary_is_refused_in_one_line(store, tmp_path, case):
    kwargs, message = REFUSALS[case]
    path, _ = make_summary(tmp_path, store, **kwargs)
    with pytest.raises(DataError, match=message) as err:
        load_summaries([path], task="rpe")
    one_line(err, path)


def test_metrics_agree_to_one_millionth_relative(store, tmp_path):
    near, numbers = make_summary(tmp_path, store, log_factors={"rpe_auc@5": 1 + 1e-8})
    assert load_summaries([near])[0].metrics["rpe_auc@5"] == numbers["rpe_auc@5"]
    far, _ = make_summary(tmp_path, store, log_factors={"rpe_auc@5": 1 + 1e-5})
    with pytest.raises(DataError, match="logged 'rpe_auc_at_5'") as err:
        load_summaries([far])
    one_line(err, far)


def test_wrong_task_duplicates_and_a_failed_step_write_nothing(store, tmp_path):
    sim, _ = make_summary(tmp_path, store, task="similarity")
    with pytest.raises(DataError, match="this table needs 'rpe' summaries") as err:
        load_summaries([sim], task="rpe")
    one_line(err, sim)
    a, _ = make_summary(tmp_path, store)
    b, _ = make_summary(tmp_path, store)
    with pytest.raises(DataError, match="same row") as err:
        build_table("rpe_mvsec", load_summaries([a, b]))
    assert str(a) in one_line(err, b)
    out_csv, out_md, out_runs = tmp_path / "x.csv", tmp_path / "x.md", tmp_path / "x.runs.csv"
    rid = tmp_path / "x.run_id"
    with pytest.raises(DataError):
        table_step(PARAMS, "rpe_mvsec", [a, b], out_csv, out_md, out_runs, rid)
    assert not any(f.exists() for f in (out_csv, out_md, out_runs, rid))
    with pytest.raises(EinexusError, match="unknown table 'rpe_ec2'"):
        table_step(PARAMS, "rpe_ec2", [a], out_csv, out_md, out_runs, rid)


# --- Fig. 6 --------------------------------------------------------------------------------------------


def test_figure_temporal_step(store, tmp_path):
    made = {}
    for train in (200.0, 100.0):
        for infer in (800.0, 50.0, 100.0, 200.0, 400.0):
            made[("Ours (SuperPoint)", train, infer)] = make_summary(
                tmp_path, store, task="similarity", train_dt_ms=train, infer_dt_ms=infer
            )
    for infer in (50.0, 100.0, 200.0, 400.0, 800.0):
        made[("HyperE2VID", None, infer)] = make_summary(
            tmp_path, store, task="similarity", method="HyperE2VID", infer_dt_ms=infer, representation=""
        )
    out_csv, out_png, rid = (
        tmp_path / "fig" / "temporal.csv",
        tmp_path / "fig" / "temporal.png",
        tmp_path / "f.id",
    )
    figure_temporal_step(PARAMS, [p for p, _ in made.values()], out_csv, out_png, rid)

    df = pd.read_csv(out_csv)
    assert df.columns.tolist() == [
        "method",
        "train_dt_ms",
        "infer_dt_ms",
        "repeatability@1",
        "repeatability@1_paper",
        "vda@1",
        "vda@1_paper",
        "run_id",
    ]
    assert df["method"].tolist() == ["HyperE2VID"] * 5 + ["Ours (SuperPoint)"] * 10
    assert df["train_dt_ms"].tolist()[5:] == [100.0] * 5 + [200.0] * 5
    assert df["infer_dt_ms"].tolist()[:5] == [50.0, 100.0, 200.0, 400.0, 800.0]
    ours = df[(df["train_dt_ms"] == 200) & (df["infer_dt_ms"] == 400)].iloc[0]
    assert ours["repeatability@1_paper"] == 0.17 and ours["vda@1_paper"] == 45.135
    assert ours["vda@1"] == made[("Ours (SuperPoint)", 200.0, 400.0)][1]["vda@1"]
    assert df["repeatability@1_paper"].iloc[0] == 0.145

    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    labels = plot_temporal(df, tmp_path / "again.png")
    assert labels == [
        "HyperE2VID",
        "HyperE2VID (paper)",
        "Ours (SuperPoint), trained Δt = 100 ms",
        "Ours (SuperPoint), trained Δt = 100 ms (paper)",
        "Ours (SuperPoint), trained Δt = 200 ms",
        "Ours (SuperPoint), trained Δt = 200 ms (paper)",
    ]
    import matplotlib.image

    image = matplotlib.image.imread(out_png)
    assert image.shape[0] > 300 and image.shape[1] > 1000
    run = client().get_run(rid.read_text().strip())
    assert run.info.status == "FINISHED" and run.data.metrics["num_rows"] == 15
    assert sorted(a.path for a in client().list_artifacts(run.info.run_id)) == [
        "temporal.csv",
        "temporal.png",
    ]


def test_a_baseline_without_a_window_is_a_flat_line_at_every_window(store, tmp_path):
    """A reconstruction reads all the events, not a window: its one summary is drawn at each Δt."""
    made = [
        make_summary(tmp_path, store, task="similarity", train_dt_ms=400.0, infer_dt_ms=infer)[0]
        for infer in (200.0, 400.0)
    ]
    flat, numbers = make_summary(tmp_path, store, task="similarity", method="E2VID+", representation="")
    out_csv = tmp_path / "fig" / "temporal.csv"
    figure_temporal_step(PARAMS, [*made, flat], out_csv, tmp_path / "t.png", tmp_path / "t.id")
    df = pd.read_csv(out_csv)
    baseline = df[df["method"] == "E2VID+"]
    assert baseline["infer_dt_ms"].tolist() == [200.0, 400.0]
    assert (baseline["vda@1"] == numbers["vda@1"]).all() and baseline["train_dt_ms"].isna().all()
    assert baseline["repeatability@1_paper"].tolist() == [0.141, 0.141]  # the paper's flat E2VID+ line


def test_figure_temporal_needs_the_windows(store, tmp_path):
    path, _ = make_summary(tmp_path, store, task="similarity", train_dt_ms=100.0)
    with pytest.raises(DataError, match="'infer_dt_ms' is empty") as err:
        figure_temporal_step(PARAMS, [path], tmp_path / "a.csv", tmp_path / "a.png", tmp_path / "a.id")
    one_line(err, path)
    student, _ = make_summary(tmp_path, store, task="similarity", infer_dt_ms=100.0)
    with pytest.raises(DataError, match="'train_dt_ms' is empty") as err:
        figure_temporal_step(PARAMS, [student], tmp_path / "a.csv", tmp_path / "a.png", tmp_path / "a.id")
    one_line(err, student)
    assert not (tmp_path / "a.png").exists()


def test_reads_what_the_evaluation_step_writes(store, tmp_path):
    """Contract with ``einexus.evaluate.summary``: its CSV and its logged metrics pass the cross-check."""
    from einexus.evaluate import summary as summary_module

    items = pd.DataFrame(
        {
            "status": ["ok", "ok", "ok", "too_few_matches"],
            "pose_error": [1.0, 4.0, 12.0, np.nan],
            "inlier_ratio": [0.5, 0.25, 0.125, np.nan],
        }
    )
    c = client()
    run_id = c.create_run(store["evaluate"], run_name="contract").info.run_id
    meta = {
        "dataset": "mvsec",
        "extractor": "superpoint",
        "method": "Ours",
        "matcher": "MNN",
        "run_id": run_id,
    }
    meta |= {"representation": "voxel", "teacher_source": "official", "student_source": "lfd"}
    table = summary_module.summarize(items, "rpe", meta, count_failures=False)
    path = tmp_path / "eval_summary.csv"
    table.to_csv(path, index=False)
    now = int(time.time() * 1000)
    metrics = summary_module.summary_metrics(table)
    c.log_batch(
        run_id, metrics=[mlflow.entities.Metric(metric_key(k), v, now, 0) for k, v in metrics.items()]
    )
    c.set_terminated(run_id, "FINISHED")
    (s,) = load_summaries([path], task="rpe")
    assert s.num_failed == 1 and s.failures == "too_few_matches:1" and s.count_failures == "False"
    assert s.metrics["rpe_inlier"] == pytest.approx(0.875 / 3)
    df = build_table("rpe_mvsec", [s])
    assert df["failures"].tolist() == [1] and df["rpe_auc@20_paper"].tolist() == [24.0]
