"""Latency measurement and the inference-time table, without trained models."""

from __future__ import annotations

import math

import pytest
import torch

from einexus.errors import EinexusError
from einexus.report.inference_time import STAGES, inference_table, model_name
from einexus.steps.inference_time import Timing


def test_timing_warms_up_then_times_each_repeat() -> None:
    calls = []
    timing = Timing(warmup=2, repeats=3, device=torch.device("cpu"))
    times, result = timing.measure(lambda: calls.append(1) or len(calls))
    assert len(calls) == 5 and result == 5  # the result is the last timed call's
    assert len(times) == 3 and all(t >= 0 for t in times)
    with pytest.raises(EinexusError, match="repeats >= 1"):
        Timing(warmup=0, repeats=0, device=torch.device("cpu"))


def test_models_are_named_as_the_paper_names_them() -> None:
    assert model_name("superpoint", "MNN") == "SP+MNN"
    assert model_name("silk", "LG (f.s.)") == "SiLK+LG"


def _row(extractor: str, matcher: str, ms: float) -> dict:
    return {
        "method": "Ours", "extractor": extractor, "matcher": matcher, **dict.fromkeys(STAGES, ms),
        "teacher_source": "t", "student_source": "s", "matcher_source": "", "device": "cpu", "num_pairs": 3,
    }  # fmt: skip


def test_table_puts_the_papers_figures_beside_ours_and_names_untimed_baselines() -> None:
    rows = [_row("superpoint", "MNN", 2.0), _row("disk", "MNN", 5.0)]
    rows.append(_row("superpoint", "MNN", 3.0) | {"method": "HyperE2VID", "student_source": "net"})
    not_timed = {"E2VID+": "no weights", "FireNet": "no weights"}
    table = inference_table(rows, "run1", not_timed)
    ours = table[table["method"] == "Ours"].set_index("model")
    assert ours.loc["SP+MNN", "total_ms"] == 6.0
    assert ours.loc["SP+MNN", "extractor_ms_paper"] == 19.1 and ours.loc["SP+MNN", "matcher_ms_paper"] == 36.5
    assert math.isnan(ours.loc["DISK+MNN", "extractor_ms_paper"])  # not in the paper
    timed = table[table["method"] == "HyperE2VID"].iloc[0]
    assert timed["total_ms"] == 9.0 and timed["weights"] == "teacher t; reconstruction net"
    untimed = table[table["method"].isin(not_timed)]
    # E2VID+ has a paper row for SP+MNN only; FireNet is not in the paper but is listed as not run
    assert sorted(zip(untimed["method"], untimed["model"], strict=True)) == [
        ("E2VID+", "SP+MNN"), ("FireNet", "DISK+MNN"), ("FireNet", "SP+MNN"),
    ]  # fmt: skip
    e2vid = untimed[untimed["method"] == "E2VID+"].iloc[0]
    assert e2vid["data_processing_ms_paper"] == 10.9 and math.isnan(e2vid["data_processing_ms"])
    assert e2vid["weights"] == "not run: no weights"
