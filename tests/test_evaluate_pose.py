"""Relative pose of one pair from matched features, its failure statuses, and the RPE summary."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from einexus.evaluate.pose import METRIC_COLUMNS, evaluate_pair
from einexus.evaluate.summary import SUMMARY_COLUMNS, summarize, summary_metrics
from einexus.features import Features, MatcherConfig
from einexus.geometry import make_pose
from einexus.metrics import estimate_relative_pose

torch.set_num_threads(1)

W, H = 346, 260
K = np.array([[220.0, 0.0, 172.3], [0.0, 221.0, 128.9], [0.0, 0.0, 1.0]])
MATCHER = MatcherConfig()


def rotation(axis, deg) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.radians(deg)
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * Kx + (1 - np.cos(a)) * Kx @ Kx


def synthetic_pair(n: int = 120, seed: int = 0):
    """Two views of random 3-D points with a known ``T_0to1``; features at the exact projections."""
    rng = np.random.default_rng(seed)
    T = make_pose(rotation([0.2, 1.0, 0.1], 8.0), [0.3, -0.05, 0.1])
    X = np.c_[rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(3, 8, n)]

    def project(P):
        p = P @ K.T
        return p[:, :2] / p[:, 2:]

    x0 = project(X)
    x1 = project(X @ T[:3, :3].T + T[:3, 3])
    desc = rng.normal(size=(n, 64)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)

    def feats(x, d):  # keypoints in the pixel-edge convention: pixel centre + 0.5
        return Features((x + 0.5).astype(np.float32), np.ones(len(x), np.float32), d)

    return feats(x0, desc), feats(x1, desc.copy()), T


def test_known_pose_is_recovered():
    f0, f1, T = synthetic_pair()
    row = evaluate_pair(f0, f1, K, K, T, MATCHER, num_events=500)
    assert list(row) == METRIC_COLUMNS
    assert row["status"] == "ok" and row["num_matches"] == 120
    assert row["num_correct"] == row["num_correct_3px"] == 120 and row["match_precision"] == 1.0
    assert row["inlier_ratio"] > 0.95 and row["num_inliers"] == round(row["inlier_ratio"] * 120)
    # tight enough that a half-pixel convention slip (keypoints not shifted back by 0.5) would fail
    assert row["err_R"] < 0.02 and row["err_t"] < 0.05
    assert row["pose_error"] == max(row["err_R"], row["err_t"])


def test_matches_off_their_ground_truth_epipolar_lines_are_not_correct():
    """Thirty of 120 image-side keypoints are rolled among themselves, so their matches pair a point with
    another one's projection: they are counted as matches, but not as correct ones."""
    f0, f1, T = synthetic_pair()
    kpts = f1.keypoints.copy()
    kpts[:30] = np.roll(kpts[:30], 1, axis=0)
    rolled = Features(kpts, f1.scores, f1.descriptors)
    row = evaluate_pair(f0, rolled, K, K, T, MATCHER)
    assert row["num_matches"] == 120
    assert 90 <= row["num_correct"] <= 93  # a wrong match may still fall within 1 px of its line
    assert row["match_precision"] == row["num_correct"] / 120
    # a match 2 px off its epipolar line is correct at 3 px, not at 1 px
    shifted = f1.keypoints.copy()
    shifted[:10, 1] += 2.0  # down, across the epipolar lines of a baseline mostly along x
    row = evaluate_pair(f0, Features(shifted, f1.scores, f1.descriptors), K, K, T, MATCHER)
    assert row["num_correct"] == 110 and row["num_correct_3px"] == 120


def test_the_inlier_ratio_is_the_authors_after_the_cheirality_check():
    """Ten of sixty matched points lie behind both cameras: they fit the essential matrix (RANSAC's mask
    keeps them, 60/60) but not the pose (recoverPose's cheirality check drops them). ``inlier_ratio`` and
    ``num_inliers`` follow the authors' and SuperGlue's mask: 50/60."""
    f0, f1, T = synthetic_pair(n=50)
    rng = np.random.default_rng(1)
    X = np.c_[rng.uniform(-2, 2, 10), rng.uniform(-1.5, 1.5, 10), rng.uniform(-8, -3, 10)]
    X1 = X @ T[:3, :3].T + T[:3, 3]
    assert (X1[:, 2] < 0).all()

    def project(P):
        p = P @ K.T
        return (p[:, :2] / p[:, 2:] + 0.5).astype(np.float32)

    desc = rng.normal(size=(10, 64)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)

    def joined(f, extra):
        return Features(np.r_[f.keypoints, extra], np.ones(60, np.float32), np.r_[f.descriptors, desc])

    g0, g1 = joined(f0, project(X)), joined(f1, project(X1))
    row = evaluate_pair(g0, g1, K, K, T, MATCHER)
    assert row["status"] == "ok" and row["num_matches"] == 60 and row["pose_error"] < 0.1
    ransac = estimate_relative_pose(g0.pixels, g1.pixels, K, K).num_inliers
    assert ransac == 60  # the other definition, which rpe_inlier used to report
    assert row["num_inliers"] == 50 and row["inlier_ratio"] == pytest.approx(50 / 60)


def test_half_pixel_convention_matters():
    """The same keypoints read with pixel centres at +0.5 (forgetting the shift) give a worse pose."""
    f0, f1, T = synthetic_pair()
    K_shifted = K.copy()
    K_shifted[:2, 2] -= 0.5  # equivalent to not subtracting 0.5 from the keypoints
    good = evaluate_pair(f0, f1, K, K, T, MATCHER)["pose_error"]
    bad = evaluate_pair(f0, f1, K_shifted, K_shifted, T, MATCHER)["pose_error"]
    assert bad > 2 * good


def test_wrong_ground_truth_gives_a_large_error():
    f0, f1, T = synthetic_pair()
    other = make_pose(rotation([1.0, 0.0, 0.0], 20.0), [0.0, 0.3, 0.0])
    row = evaluate_pair(f0, f1, K, K, other, MATCHER)
    assert row["status"] == "ok" and row["pose_error"] > 10


def test_failed_pairs_are_statuses_with_infinite_error():
    f0, f1, T = synthetic_pair()
    empty = Features.empty(64)
    row = evaluate_pair(empty, f1, K, K, T, MATCHER, num_events=0)
    assert row["status"] == "no_events" and row["pose_error"] == math.inf
    row = evaluate_pair(empty, f1, K, K, T, MATCHER, num_events=3)
    assert row["status"] == "no_keypoints" and row["num_kpts0"] == 0 and row["num_kpts1"] == 120
    assert evaluate_pair(f0, empty, K, K, T, MATCHER)["status"] == "no_keypoints"

    def first(f, n):
        return Features(f.keypoints[:n], f.scores[:n], f.descriptors[:n])

    row = evaluate_pair(first(f0, 4), first(f1, 4), K, K, T, MATCHER)
    assert row["status"] == "too_few_matches" and row["num_matches"] == 4 and row["err_R"] == math.inf
    row = evaluate_pair(first(f0, 8), first(f1, 8), K, K, T, MATCHER, min_matches=10)
    assert row["status"] == "too_few_matches"
    # 8 matches that all sit on one pixel: RANSAC cannot estimate anything
    same = Features(np.full((8, 2), 50.5, np.float32), f0.scores[:8], f0.descriptors[:8])
    row = evaluate_pair(same, first(f1, 8), K, K, T, MATCHER)
    assert row["status"] == "ransac_failed" and row["num_matches"] == 8 and row["pose_error"] == math.inf


def test_unmatched_descriptors_are_too_few_matches():
    f0, f1, T = synthetic_pair(n=30)
    # descriptors of side 1 all equal: every point of side 0 picks the same one, one mutual match
    flat = Features(f1.keypoints, f1.scores, np.tile(f1.descriptors[:1], (30, 1)))
    row = evaluate_pair(f0, flat, K, K, T, MATCHER)
    assert row["status"] == "too_few_matches" and row["num_matches"] <= 1


def crafted_pairs() -> pd.DataFrame:
    inf, nan = math.inf, math.nan
    return pd.DataFrame(
        {
            "status": ["ok", "ok", "ok", "too_few_matches", "ransac_failed"],
            "inlier_ratio": [0.5, 0.7, 0.9, nan, nan],
            "pose_error": [1.0, 7.0, 15.0, inf, 3.0],  # a failed pair's number is ignored
        }
    )


def test_rpe_summary_from_a_crafted_table():
    meta = {
        "dataset": "mvsec",
        "extractor": "superpoint",
        "method": "Ours",
        "matcher": "MNN",
        "representation": "voxel",
        "train_dt_ms": 100,
        "infer_dt_ms": 50,
        "losses": "feats+score+desc",
        "teacher_source": "official:superpoint_v1.pth",
        "student_source": "trained:x",
        "run_id": "r1",
    }
    s = summarize(crafted_pairs(), "rpe", meta, count_failures=False)
    assert list(s.columns) == SUMMARY_COLUMNS["rpe"]
    assert list(s.columns[17:]) == [
        "rpe_inlier", "rpe_ratio@5", "rpe_ratio@10", "rpe_ratio@20", "rpe_auc@5", "rpe_auc@10", "rpe_auc@20",
    ]  # fmt: skip
    r = s.iloc[0]
    assert (r["train_dt_ms"], r["infer_dt_ms"], r["losses"]) == ("100", "50", "feats+score+desc")
    assert (r["num_items"], r["num_ok"]) == (5, 3)
    assert r["failures"] == "ransac_failed:1;too_few_matches:1"
    assert r["rpe_inlier"] == pytest.approx(0.7)
    # errors [1, 7, 15, inf, inf]: failures are misses
    assert (r["rpe_ratio@5"], r["rpe_ratio@10"], r["rpe_ratio@20"]) == pytest.approx((0.2, 0.4, 0.6))
    # dropped failures: curve over [1, 7, 15]: AUC@5 = (1*(1/3)/2 + 4*(1/3)) / 5 = 0.3
    assert r["rpe_auc@5"] == pytest.approx(30.0)
    counted = summarize(crafted_pairs(), "rpe", meta, count_failures=True).iloc[0]
    # kept as infinite errors, n = 5: (1*0.2/2 + 4*0.2) / 5 = 0.18
    assert counted["rpe_auc@5"] == pytest.approx(18.0)
    assert counted["rpe_ratio@5"] == pytest.approx(0.2)


def test_an_auc_over_no_successful_pair_is_empty_not_zero(tmp_path):
    """Every pair failed: with failures left out the AUC is over zero pairs (NaN, an empty CSV cell, not
    logged); counted as infinite errors it is a measured 0. The failures and the ratios (misses) stay."""
    failed = crafted_pairs().assign(status=["too_few_matches"] * 3 + ["no_keypoints", "ransac_failed"])
    dropped = summarize(failed, "rpe", {"method": "Ours"}, count_failures=False)
    r = dropped.iloc[0]
    assert r["num_ok"] == 0 and r["failures"] == "too_few_matches:3;no_keypoints:1;ransac_failed:1"
    assert all(math.isnan(r[f"rpe_auc@{t}"]) for t in (5, 10, 20)) and math.isnan(r["rpe_inlier"])
    assert r["rpe_ratio@20"] == 0.0
    assert "rpe_auc@20" not in summary_metrics(dropped) and summary_metrics(dropped)["num_ok"] == 0.0
    path = tmp_path / "s.csv"
    dropped.to_csv(path, index=False)
    assert pd.read_csv(path, keep_default_na=False).loc[0, "rpe_auc@20"] == ""
    counted = summarize(failed, "rpe", {"method": "Ours"}, count_failures=True).iloc[0]
    assert counted["rpe_auc@20"] == 0.0


def test_summary_round_trips_through_csv(tmp_path):
    s = summarize(crafted_pairs(), "rpe", {"method": "Image-Image"}, count_failures=False)
    path = tmp_path / "s.csv"
    s.to_csv(path, index=False)
    back = pd.read_csv(path, keep_default_na=False)
    assert list(back.columns) == SUMMARY_COLUMNS["rpe"] and back.loc[0, "infer_dt_ms"] == ""
    assert back.loc[0, "rpe_auc@5"] == pytest.approx(30.0)
