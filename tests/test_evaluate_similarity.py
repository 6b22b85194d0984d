"""Features of one image or event window, and the per-frame similarity metrics (identity ground truth)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F

from einexus.data.sequence import EventWindow
from einexus.evaluate.similarity import METRIC_COLUMNS, evaluate_frame, mutual_pairs
from einexus.evaluate.summary import SUMMARY_COLUMNS, summarize, summary_metrics
from einexus.event_input import EventInput
from einexus.features import (
    DetectionConfig,
    Features,
    MatcherConfig,
    extract_features,
    image_features,
    student_event_features,
    teacher_event_features,
)
from einexus.models.registry import new_image_extractor
from einexus.models.scores import logits_to_scores

torch.set_num_threads(1)

W, H = 64, 48
MATCHER = MatcherConfig(dual_softmax=True, temperature=0.1, threshold=0.0)


def features(kpts, desc=None, seed=0) -> Features:
    """Features at ``kpts`` (pixel-edge convention) with random unit descriptors unless given."""
    kpts = np.asarray(kpts, dtype=np.float32).reshape(-1, 2)
    if desc is None:
        desc = np.random.default_rng(seed).normal(size=(len(kpts), 32))
    desc = np.asarray(desc, dtype=np.float32)
    desc /= np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)
    return Features(kpts, np.ones(len(kpts), np.float32), desc)


def grid_keypoints(n: int = 40, seed: int = 1) -> np.ndarray:
    """``n`` distinct pixel centres spread over the image, at least 6 px apart."""
    ys, xs = np.mgrid[4 : H - 4 : 6, 4 : W - 4 : 6]
    cells = np.stack([xs.ravel(), ys.ravel()], 1)
    pick = np.random.default_rng(seed).choice(len(cells), n, replace=False)
    return cells[pick].astype(np.float32) + 0.5


# ------------------------------------------------------------------------------------ features


def model_outputs(scores: torch.Tensor, descriptors: torch.Tensor, stride: int) -> dict:
    """What a model with these full-res probabilities returns: the scores and logits that give them.

    ``stride == 1``: the sigmoid's logit. ``stride 8``: per-cell log-probabilities, with a dustbin
    taking the rest of each cell's mass. Zero probabilities are ``-inf`` logits.
    """
    if stride == 1:
        logits = torch.log(scores) - torch.log1p(-scores)
    else:
        cells = F.pixel_unshuffle(scores, stride)
        dustbin = (1 - cells.sum(1, keepdim=True)).clamp_min(1e-6)
        logits = torch.log(torch.cat([cells, dustbin], 1))
    return {"scores": scores, "score_logits": logits, "descriptors": descriptors}


def test_extract_features_peaks_descriptors_and_mask():
    scores = torch.zeros(1, 1, H, W)
    scores[0, 0, 10, 20] = 0.9  # (x, y) = (20.5, 10.5)
    scores[0, 0, 30, 40] = 0.5
    scores[0, 0, 2, 30] = 1.0  # inside the 4-px border: removed
    desc = F.normalize(torch.randn(1, 16, H // 8, W // 8), dim=1)
    out = model_outputs(scores, desc, 8)
    f = extract_features(out, stride=8, k=10, border=4, nms_radius=4)
    assert f.keypoints.dtype == np.float32 and f.descriptors.dtype == np.float32
    np.testing.assert_array_equal(f.keypoints, [[20.5, 10.5], [40.5, 30.5]])
    np.testing.assert_allclose(f.scores, [0.9, 0.5])
    np.testing.assert_allclose(np.linalg.norm(f.descriptors, axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(f.pixels, [[20.0, 10.0], [40.0, 30.0]])
    # top-k
    assert len(extract_features(out, 8, 1, 4, 4)) == 1
    # an event mask 1 px from the second peak keeps it (3x3 dilation); the first one goes
    mask = np.zeros((H, W), bool)
    mask[31, 41] = True
    fm = extract_features(out, 8, 10, 4, 4, mask=mask)
    np.testing.assert_array_equal(fm.keypoints, [[40.5, 30.5]])
    mask[:] = False
    mask[32, 42] = True  # 2 px away: outside the dilation
    assert len(extract_features(out, 8, 10, 4, 4, mask=torch.from_numpy(mask))) == 0


def test_extract_features_stride_one_takes_the_pixel_descriptor():
    scores = torch.zeros(1, 1, H, W)
    scores[0, 0, 12, 17] = 1.0
    desc = F.normalize(torch.randn(1, 8, H, W), dim=1)
    f = extract_features(model_outputs(scores, desc, 1), 1, 5, 4, 4)
    np.testing.assert_allclose(f.descriptors[0], desc[0, :, 12, 17].numpy(), atol=1e-6)


@pytest.mark.parametrize("stride", [1, 8])
def test_saturated_probabilities_are_ranked_by_their_logits(stride):
    """A confident detector saturates float32 probabilities at 1; ties must not fall to raster order.

    DISK puts thousands of pixels at exactly 1.0, and ranking them by probability kept only the
    image's top rows. The strongest logit, at the bottom of the map, must come first.
    """
    rows = [8, 20, 36]
    if stride == 1:
        logits = torch.full((1, 1, H, W), -30.0)
        for r, v in zip(rows, [30.0, 40.0, 60.0], strict=True):
            logits[0, 0, r, 20] = v
    else:
        logits = torch.full((1, 65, H // 8, W // 8), -30.0)
        logits[:, 64] = 0.0
        for r, v in zip(rows, [30.0, 40.0, 60.0], strict=True):
            logits[0, (r % 8) * 8 + 4, r // 8, 2] = v  # pixel (row r, column 20)
    scores = logits_to_scores(logits, stride, H, W)
    assert int((scores == 1.0).sum()) == 3  # all three saturate
    desc = F.normalize(torch.randn(1, 8, H // stride, W // stride), dim=1)
    out = {"scores": scores, "score_logits": logits, "descriptors": desc}
    f = extract_features(out, stride, 2, 4, 4)
    np.testing.assert_array_equal(f.pixels, [[20, 36], [20, 20]])
    np.testing.assert_allclose(f.scores, [1.0, 1.0])


def test_zero_keypoints_are_a_value_not_an_error():
    out = model_outputs(torch.zeros(1, 1, H, W), torch.randn(1, 24, H // 8, W // 8), 8)
    f = extract_features(out, 8, 100, 4, 4)
    assert len(f) == 0 and f.keypoints.shape == (0, 2) and f.descriptors.shape == (0, 24)
    assert MATCHER.match(f, features(grid_keypoints(5))).shape == (0, 2)
    with pytest.raises(ValueError):
        Features(np.zeros((3, 2), np.float32), np.zeros(2, np.float32), np.zeros((3, 4), np.float32))


class Exploding(torch.nn.Module):
    stride, descriptor_dim = 8, 12

    def forward(self, x):  # pragma: no cover - must not be called
        raise AssertionError("the model must not run on an empty window")


def test_event_features_of_an_empty_window_do_not_run_the_model():
    empty = EventWindow(np.zeros(0, np.float32), np.zeros(0, np.float32), np.zeros(0), np.zeros(0, np.int8))
    cfg = DetectionConfig()
    f = student_event_features(Exploding(), EventInput("voxel", 5, 100), empty, (0.0, 0.1), H, W, cfg)
    assert len(f) == 0 and f.descriptors.shape == (0, 12)
    assert len(teacher_event_features(Exploding(), empty, H, W, cfg)) == 0


def test_teacher_on_events_keeps_keypoints_near_events():
    torch.manual_seed(0)
    model = new_image_extractor("superpoint").eval()
    rng = np.random.default_rng(0)
    n = 300
    x = rng.uniform(10, 30, n).astype(np.float32)  # events only in the left part of the image
    y = rng.uniform(10, 40, n).astype(np.float32)
    events = EventWindow(x, y, np.sort(rng.uniform(0, 0.1, n)), np.where(rng.random(n) < 0.5, 1, -1))
    cfg = DetectionConfig(k=50, border=4, nms_radius=2)
    f = teacher_event_features(model, events, H, W, cfg)
    assert len(f) > 0
    assert f.keypoints[:, 0].max() < 31.5 + 1 and f.keypoints[:, 0].min() > 9.5 - 1
    # the image side has no mask: keypoints anywhere
    frame = (rng.random((H, W)) * 255).astype(np.uint8)
    fi = image_features(model, frame, cfg)
    assert len(fi) > 0 and fi.keypoints[:, 0].max() > 32


# ------------------------------------------------------------------------------- frame metrics


def test_mutual_pairs_drop_one_sided_neighbours():
    k0 = np.array([[0.0, 0.0], [10.0, 0.0], [10.8, 0.0]])
    k1 = np.array([[0.5, 0.0], [10.6, 0.0]])
    i, j = mutual_pairs(k0, k1, 1.0)
    # 0<->0 mutual; 1->1 (0.6 px) but 1's nearest in k0 is 2 (0.2 px): only 2<->1
    assert i.tolist() == [0, 2] and j.tolist() == [0, 1]
    assert mutual_pairs(k0, k1, 0.3)[0].tolist() == [2]


def test_identical_features_score_perfectly():
    f = features(grid_keypoints(40))
    row = evaluate_frame(f, f, W, H, MATCHER, num_events=1000)
    assert row["status"] == "ok" and list(row) == METRIC_COLUMNS
    for e in (1, 3):
        assert row[f"repeatability@{e}"] == 1.0
        assert row[f"vdd@{e}"] == pytest.approx(0.0, abs=1e-6)
        assert row[f"vda@{e}"] == pytest.approx(0.0, abs=0.05)
        assert row[f"mma@{e}"] == 1.0
    assert row["num_matches"] == 40 and row["mr"] == 1.0
    assert row["he_inlier"] == 1.0 and row["he_error"] == pytest.approx(0.0, abs=1e-6)


def test_shifted_keypoints_and_descriptor_noise():
    k = grid_keypoints(40)
    rng = np.random.default_rng(3)
    desc = rng.normal(size=(40, 32))
    f0 = features(k, desc)
    f1 = features(k + np.float32([2.0, 0.0]), desc + 0.1 * rng.normal(size=desc.shape))
    row = evaluate_frame(f0, f1, W, H, MATCHER, num_events=10)
    assert row["repeatability@1"] == 0.0 and row["repeatability@3"] == 1.0
    assert math.isnan(row["vdd@1"]) and math.isnan(row["vda@1"])  # no pair within 1 px
    d0, d1 = f0.descriptors, f1.descriptors
    assert row["vdd@3"] == pytest.approx(np.linalg.norm(d0 - d1, axis=1).mean(), rel=1e-5)
    assert 0 < row["vda@3"] < 30
    assert row["mma@1"] == 0.0 and row["mma@3"] == 1.0
    # the homography is a 2 px translation: mean corner error 2 px
    assert row["status"] == "ok" and row["he_error"] == pytest.approx(2.0, abs=1e-3)


def test_failures_are_statuses():
    f = features(grid_keypoints(40))
    none = Features.empty(32)
    assert evaluate_frame(none, f, W, H, MATCHER, num_events=0)["status"] == "no_events"
    row = evaluate_frame(none, f, W, H, MATCHER, num_events=5)
    assert row["status"] == "no_keypoints" and row["num_kpts0"] == 0 and row["he_error"] == math.inf
    assert evaluate_frame(f, none, W, H, MATCHER)["status"] == "no_keypoints"
    few = features(grid_keypoints(4))
    row = evaluate_frame(few, few, W, H, MATCHER, min_matches=5)
    assert row["status"] == "too_few_matches" and row["num_matches"] == 4
    assert row["repeatability@1"] == 1.0 and row["he_error"] == math.inf
    # 4 matches suffice when min_matches allows it
    assert evaluate_frame(few, few, W, H, MATCHER, min_matches=4)["status"] == "ok"
    # 6 matches on one line: no homography
    line = features(np.c_[np.arange(6) * 6 + 10.5, np.full(6, 20.5)])
    assert evaluate_frame(line, line, W, H, MATCHER)["status"] == "homography_failed"


def test_plain_mnn_matcher():
    f = features(grid_keypoints(10))
    m = MatcherConfig(dual_softmax=False, threshold=0.0).match(f, f)
    assert m.tolist() == [[i, i] for i in range(10)]


# -------------------------------------------------------------------------------------- summary


def crafted_frames() -> pd.DataFrame:
    nan, inf = math.nan, math.inf
    rows = [
        # repeatability@1, @3, vdd@1, vdd@3, vda@1, vda@3, mma@1, mma@3, mr, he_inlier, he_error
        ("ok", 0.5, 0.7, 0.2, 0.4, 10.0, 20.0, 0.3, 0.6, 0.5, 0.8, 2.0),
        ("ok", 0.7, 0.9, nan, 0.6, nan, 30.0, 0.5, 0.8, 0.7, 0.6, 4.0),
        ("too_few_matches", 0.0, 0.1, nan, nan, nan, nan, 0.0, 0.0, 0.01, nan, inf),
        ("no_events", nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, inf),
        ("too_few_matches", 0.1, 0.2, nan, nan, nan, nan, 0.0, 0.0, 0.02, nan, 12.0),  # error ignored
    ]
    cols = [
        "status", "repeatability@1", "repeatability@3", "vdd@1", "vdd@3", "vda@1", "vda@3",
        "mma@1", "mma@3", "mr", "he_inlier", "he_error",
    ]  # fmt: skip
    return pd.DataFrame(rows, columns=cols)


def test_similarity_summary_from_a_crafted_table():
    meta = {"dataset": "mvsec", "extractor": "silk", "method": "Ours", "matcher": "MNN", "run_id": "abc"}
    s = summarize(crafted_frames(), "similarity", meta, count_failures=False)
    assert list(s.columns) == SUMMARY_COLUMNS["similarity"]
    assert list(s.columns[:17]) == [
        "dataset", "task", "extractor", "method", "matcher", "representation", "train_dt_ms",
        "infer_dt_ms", "losses", "teacher_source", "student_source", "matcher_source", "run_id", "num_items",
        "num_ok", "failures", "count_failures",
    ]  # fmt: skip
    r = s.iloc[0]
    assert (r["task"], r["extractor"], r["run_id"], r["representation"]) == ("similarity", "silk", "abc", "")
    assert (r["num_items"], r["num_ok"]) == (5, 2)
    assert r["failures"] == "too_few_matches:2;no_events:1" and not r["count_failures"]
    # keypoint measures count every frame that has them, matched or not; nan (undefined) is skipped
    assert r["repeatability@1"] == pytest.approx(0.325) and r["repeatability@3"] == pytest.approx(0.475)
    assert r["vdd@1"] == pytest.approx(0.2) and r["vda@3"] == pytest.approx(25.0)
    assert r["mma@3"] == pytest.approx(0.35) and r["mr"] == pytest.approx(0.3075)
    assert r["he_inlier"] == pytest.approx(0.7)  # the homography's inliers only where it was estimated
    # corner errors [2, 4, inf, inf, inf]: ratios over all five frames
    assert (r["he_ratio@3"], r["he_ratio@5"], r["he_ratio@10"]) == pytest.approx((0.2, 0.4, 0.4))
    # count_failures=False: curve over [2, 4] -> AUC@5 = (2*0.5/2 + 2*(0.5+1)/2 + 1*1) / 5 = 0.6
    assert r["he_auc@5"] == pytest.approx(60.0)
    counted = summarize(crafted_frames(), "similarity", meta, count_failures=True).iloc[0]
    # n = 5: (2*0.2/2 + 2*(0.2+0.4)/2 + 1*0.4) / 5 = 0.24
    assert counted["count_failures"] and counted["he_auc@5"] == pytest.approx(24.0)
    assert counted["he_ratio@5"] == pytest.approx(0.4)
    metrics = summary_metrics(s)
    assert metrics["he_auc@5"] == pytest.approx(60.0) and metrics["num_ok"] == 2


def test_empty_summary_is_well_defined():
    s = summarize(pd.DataFrame({"status": []}), "similarity", {}, count_failures=False).iloc[0]
    assert s["num_items"] == 0 and s["failures"] == ""
    assert math.isnan(s["he_auc@3"]) and math.isnan(s["repeatability@1"])  # over no frames: no measurement
