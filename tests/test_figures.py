"""The result figures say what they show: units as in the tables, whole training steps, the extractor's
display name, a legend entry for every kind of mark, and a note where an AUC is over no pairs."""

from __future__ import annotations

import json
import math

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from tiny_sequences import write_tiny_pairs, write_tiny_sequence

from einexus.pairs_file import read_pairs
from einexus.report.figure_lfd_steps import plot_lfd_steps
from einexus.report.figure_lightglue_steps import plot_curve
from einexus.report.figure_nms_topk import plot_nms_topk
from einexus.report.figure_pairs import figure_benchmark_pairs


@pytest.fixture
def drawn(monkeypatch) -> list:
    """The figures that the plotting functions close, kept for inspection."""
    figures: list = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig: (figures.append(fig), real_close(fig)))
    return figures


def texts(fig) -> set[str]:
    """Every text drawn on the figure: titles, axis labels, tick labels, legends, annotations."""
    return {t.get_text() for t in fig.findobj(plt.Text)}


def nms_topk_sweep() -> pd.DataFrame:
    rows = []
    for metric, value, paper in (("repeatability@1", 0.3, 0.31), ("rpe_auc@20_mnn", 0.47, 0.40),
                                 ("rpe_auc@20_lg", 0.25, math.nan)):  # fmt: skip
        for radius in (0, 4):
            for k in (64, 128):
                n = 4 if metric == "repeatability@1" else 20  # frames, pairs
                setting = {"metric": metric, "nms_radius": radius, "top_k": k, "value": value, "paper": paper}
                rows.append(setting | {"num_items": n, "num_ok": n, "extractor": "superpoint"})
    return pd.DataFrame(rows)


def test_nms_topk_plots_aucs_in_percent_as_the_tables_do(tmp_path, drawn):
    plot_nms_topk(nms_topk_sweep(), tmp_path / "f.png")
    fig = drawn[0]
    repeatability, mnn, lg = fig.axes[:3]
    assert mnn.get_ylabel() == "RPE AUC@20 (%)" and lg.get_ylabel() == "RPE AUC@20 (%)"
    assert {float(v) for line in mnn.lines for v in line.get_ydata()} == {47.0, 40.0}  # reproduced, paper
    assert {float(v) for line in repeatability.lines for v in line.get_ydata()} == {0.3, 0.31}
    assert "SuperPoint Ours, 20 pairs, 4 frames" in fig._suptitle.get_text()
    assert "superpoint" not in fig._suptitle.get_text()
    assert (tmp_path / "f.png").stat().st_size > 10_000


def lightglue_curve(auc: list[float], extractor: str = "disk") -> pd.DataFrame:
    rows = [
        {"step": s, "matcher": "LG (f.s.)", "rpe_auc@20": a, "val_precision": 0.5, "val_recall": 0.4}
        for s, a in zip((0, 1, 2), auc, strict=True)
    ]
    rows.append({"step": 0, "matcher": "MNN", "rpe_auc@20": 12.0})
    return pd.DataFrame(rows).assign(num_pairs=12, extractor=extractor)


def test_lightglue_steps_have_whole_step_ticks_a_display_name_and_say_what_each_line_is(tmp_path, drawn):
    plot_curve(lightglue_curve([10.0, 15.0, 20.0]), tmp_path / "f.png")
    fig = drawn[0]
    assert fig._suptitle.get_text() == "DISK Ours, 12 test pairs"
    for ax in fig.axes[:2]:
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert ticks and all(float(t).is_integer() for t in ticks), ticks
    legend = {t.get_text() for t in fig.axes[0].get_legend().get_texts()}
    assert legend == {"LG (f.s.), at each validation step", "MNN (untrained), same pairs"}
    assert not any("every test pair failed" in t for t in texts(fig))


def test_a_curve_over_no_successful_pair_says_so(tmp_path, drawn):
    plot_curve(lightglue_curve([math.nan] * 3, "superpoint"), tmp_path / "f.png")
    fig = drawn[0]
    assert fig._suptitle.get_text().startswith("SuperPoint Ours")
    assert "LG (f.s.): every test pair failed (AUC over no pairs)" in texts(fig)


def test_lfd_steps_say_which_curves_have_no_successful_pair(tmp_path, drawn):
    rows = [
        {"extractor": "disk", "init": "random", "main": True, "method": "Ours", "step": s,
         "val_repeatability@1": 0.1, "val_vda@1": 80.0, "rpe_auc@20": math.nan, "num_pairs": 3}
        for s in (0, 5)
    ]  # fmt: skip
    rows += [
        {"extractor": "disk", "method": "Image-Image", "rpe_auc@20": 20.0, "num_pairs": 3},
        {"extractor": "disk", "method": "Teacher on events", "rpe_auc@20": math.nan, "num_pairs": 3},
    ]
    plot_lfd_steps(pd.DataFrame(rows), tmp_path / "f.png")
    auc = drawn[0].axes[2]
    assert {t.get_text() for t in auc.texts} == {
        "Image-Image 20.0",
        "Ours, Teacher on events: every test pair failed\n(AUC over no pairs)",
    }


def test_benchmark_pairs_say_what_the_green_lines_are(tmp_path, drawn):
    seq = write_tiny_sequence(tmp_path / "tiny.h5", "tiny", seed=0)
    pairs = read_pairs(write_tiny_pairs(tmp_path / "pairs.csv", [seq], [(4, 6), (5, 8)]))
    figure_benchmark_pairs(pairs, {"tiny": seq}, tmp_path / "f.png", count=2, dt=0.2, seed=0, lines=5)
    legend = [t.get_text() for t in drawn[0].legends[0].get_texts()]
    assert legend == [
        "positive events (last 200 ms before the event time)",
        "negative events",
        "ground truth: a pixel of the event view (every 8 px, up to 5 at random) carried into the frame by "
        "its depth and the pair's pose",
        "the two ends of a correspondence",
    ]
    ax = drawn[0].axes[0]
    green = [line for line in ax.lines if line.get_color() == "limegreen"]
    assert 0 < len(green) <= 5 and (tmp_path / "f.png").stat().st_size > 10_000
    assert np.isfinite(np.concatenate([line.get_ydata() for line in green])).all()


def test_the_figure_pairs_command_records_its_run(tmp_path, monkeypatch, drawn):
    import mlflow

    from einexus import tracking
    from einexus.cli import run

    previous = mlflow.get_tracking_uri()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    tracking.init_tracking(tmp_path / "artifacts", stages=("benchmark",))
    seq = write_tiny_sequence(tmp_path / "tiny.h5", "tiny", seed=0)
    pairs = write_tiny_pairs(tmp_path / "pairs.csv", [seq], [(4, 6), (5, 8)])
    params = {"seed": 0, "benchmark": {"figure_pairs": 2}, "lfd": {"dt_ms": 200}}
    out = tmp_path / "results" / "figure_benchmark_pairs.png"
    argv = ["figure-pairs", "--params", json.dumps(params), "--pairs", str(pairs), "--sequences", str(seq),
            "--out", str(out), "--run-id", f"{out}.run_id"]  # fmt: skip
    try:
        assert run(argv) == 0
        got = mlflow.MlflowClient(tracking_uri=tracking.tracking_uri()).get_run(
            (tmp_path / "results" / "figure_benchmark_pairs.png.run_id").read_text().strip()
        )
    finally:
        mlflow.set_tracking_uri(previous)
    assert out.stat().st_size > 10_000 and len(drawn) == 1 and len(drawn[0].axes) == 2
    assert got.info.status == "FINISHED" and got.data.tags["rule"] == got.data.params["job"]
    assert got.data.params["job"] == "figure_benchmark_pairs"
    assert got.data.params["benchmark.figure_pairs"] == "2"
