"""The depth-aware rig (the supplement's EVIMO2 experiment): its two cameras, the reprojection into the event
camera, the extrinsic pose evaluation, its table and its config."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from einexus.config import resolve
from einexus.data.reproject import reprojection_maps, write_reprojected
from einexus.data.rig import RigGeometry, mount_pose, read_extrinsics
from einexus.data.sequence import Sequence
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic import SequenceSpec
from einexus.data.synthetic_rig import (
    RigCameraSpec,
    event_camera,
    rgb_camera,
    synthesize_rig_sequence,
)
from einexus.errors import ConfigError, DataError
from einexus.evaluate.rig import evaluate_rig_pairs
from einexus.evaluate.summary import summarize
from einexus.features import Features, MatcherConfig
from einexus.geometry import grid_pixels, invert_pose, project, transform, unproject
from einexus.report.summaries import TASK_METRICS, Summary
from einexus.report.tables import build_table, write_table

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "workflow/schemas/config.schema.yaml"
MOUNT = mount_pose((0.06, -0.008, 0.004), (0.8, -1.5, 0.5))  # config.yaml's evimo2.synthetic.rgb
# few, coarse render steps: these tests check geometry, not the event stream
FAST_EVENTS = SimulatorParams(contrast_pos=0.5, contrast_neg=0.5, step_quantile=0.5, min_step_s=0.01,
                              max_step_s=0.02)  # fmt: skip


@pytest.fixture(scope="module")
def rig(tmp_path_factory) -> dict[str, Path]:
    """A tiny rig recording (40x30 events, 60x45 RGB, 1 s at 10 Hz, noise-free frames), reprojected."""
    folder = tmp_path_factory.mktemp("rig")
    camera = RigCameraSpec(width=40, height=30, scale=1.5, hfov_deg=80.0, principal_offset=(0.01, -0.01),
                           T_event_rgb=MOUNT)  # fmt: skip
    spec = SequenceSpec(seed=7, duration_s=1.0, frame_rate=10.0, num_boxes=6, frame_noise=0.0,
                        simulator=FAST_EVENTS)  # fmt: skip
    paths = {k: folder / f"{k}.h5" for k in ("event", "rgb", "reprojected")}
    synthesize_rig_sequence(spec, camera, "rig_test_00", paths["event"], paths["rgb"], {"seed": "7"})
    write_reprojected(paths["event"], paths["rgb"], paths["reprojected"], {"seed": "7"})
    return paths


def test_both_cameras_see_each_rendered_point_where_the_extrinsics_put_it(rig):
    T_rgb_event = read_extrinsics(rig["rgb"])
    np.testing.assert_allclose(T_rgb_event, invert_pose(MOUNT), atol=1e-12)
    with Sequence.open(rig["event"]) as event, Sequence.open(rig["rgb"]) as rgb:
        assert (rgb.width, rgb.height) == (60, 45) and (event.width, event.height) == (40, 30)
        assert event.num_events > 0 and rgb.num_events == 0
        assert (event.dataset, rgb.dataset) == ("evimo2", "evimo2")
        np.testing.assert_allclose(rgb.T_w_c, event.T_w_c @ invert_pose(T_rgb_event), atol=1e-12)
        for i in (0, len(event.image_t) - 1):
            depth = event.depth(i)
            points = unproject(depth, event.K, grid_pixels(event.height, event.width))
            px, z = project(transform(T_rgb_event, points), rgb.K)
            inside = (
                np.isfinite(z) & (px >= 0).all(1) & (px[:, 0] <= rgb.width - 1) & (px[:, 1] <= rgb.height - 1)
            )
            seen = rgb.depth(i)[np.rint(px[inside, 1]).astype(int), np.rint(px[inside, 0]).astype(int)]
            agree = np.abs(seen - z[inside]) <= 0.02 * z[inside]
            assert inside.mean() > 0.95 and agree.mean() > 0.9  # the rest: depth edges, occlusions


def test_reprojection_maps_are_the_pixel_grid_for_one_camera_and_invalid_without_depth():
    K = event_camera(40, 30).K
    depth = np.full((30, 40), 2.0, np.float32)
    depth[3, 5] = np.nan
    map_x, map_y, valid = reprojection_maps(depth, K, K, np.eye(4), (40, 30), depth)
    xs, ys = np.meshgrid(np.arange(40), np.arange(30))
    assert not valid[3, 5] and valid.sum() == 40 * 30 - 1
    np.testing.assert_allclose(map_x[valid], xs[valid], atol=1e-4)
    np.testing.assert_allclose(map_y[valid], ys[valid], atol=1e-4)
    occluder = np.full((30, 40), 1.0, np.float32)  # the RGB camera sees something nearer everywhere
    assert not reprojection_maps(depth, K, K, np.eye(4), (40, 30), occluder)[2].any()


def test_reprojected_rgb_equals_the_event_cameras_rendering_where_valid(rig):
    with (
        Sequence.open(rig["event"]) as event,
        Sequence.open(rig["rgb"]) as rgb,
        Sequence.open(rig["reprojected"]) as rep,
    ):
        assert (rep.width, rep.height) == (event.width, event.height)
        np.testing.assert_array_equal(rep.K, event.K)
        assert rep.num_events == event.num_events
        np.testing.assert_array_equal(rep.events_between(0, 1).t, event.events_between(0, 1).t)
        for i in range(len(event.image_t)):
            truth, warped = event.image(i).astype(float), rep.image(i).astype(float)
            valid = warped > 0
            error = np.abs(truth - warped)[valid]
            # without the extrinsics and intrinsics, the RGB frame merely resized is far off
            resized = cv2.resize(rgb.image(i), (event.width, event.height), interpolation=cv2.INTER_AREA)
            assert valid.mean() > 0.9 and np.median(error) <= 1.0
            # each side samples the texture at points 1.5x apart: aliasing of its finest detail remains
            assert error.mean() < 5.0 and error.mean() < 0.6 * np.abs(truth - resized).mean()


def _projected_features(points: np.ndarray, K: np.ndarray, T: np.ndarray) -> Features:
    px, _ = project(transform(T, points), K)
    n = len(points)
    return Features((px + 0.5).astype(np.float32), np.ones(n, np.float32), np.eye(n, dtype=np.float32))


def test_rig_evaluation_recovers_the_extrinsics_and_counts_too_few_matches():
    rng = np.random.default_rng(0)
    event, rgb = event_camera(346, 260), RigCameraSpec(346, 260)
    geometry = RigGeometry(event.K, rgb_camera(rgb).K, invert_pose(MOUNT))
    z = rng.uniform(1.0, 4.0, 200)
    pixels = rng.uniform([20, 20], [326, 240], (200, 2))
    points = np.column_stack([(pixels - event.K[:2, 2]) / np.diag(event.K)[:2] * z[:, None], z])
    side0 = {"perfect": _projected_features(points, event.K, np.eye(4)),
             "few": _projected_features(points[:3], event.K, np.eye(4))}  # fmt: skip
    side1 = {"perfect": _projected_features(points, geometry.K_rgb, geometry.T_rgb_event),
             "few": _projected_features(points[:3], geometry.K_rgb, geometry.T_rgb_event)}  # fmt: skip
    items = evaluate_rig_pairs(
        [("perfect", 0, 0.5), ("few", 0, 0.5)],
        {"perfect": geometry, "few": geometry},
        lambda s, i: (side0[s], 1000),
        lambda s, i: side1[s],
        MatcherConfig(),
    )
    ok, few = items.iloc[0], items.iloc[1]
    assert ok["status"] == "ok" and ok["num_matches"] == 200 and ok["pose_error"] < 1.0
    assert few["status"] == "too_few_matches" and math.isinf(few["pose_error"])
    row = summarize(items, "rpe", {"dataset": "evimo2", "method": "Ours"}, count_failures=False).iloc[0]
    assert (row["num_items"], row["num_ok"], row["failures"]) == (2, 1, "too_few_matches:1")
    assert row["rpe_ratio@5"] == 0.5  # the failed pair is a miss


def _summary(dataset: str, method: str, path: Path) -> Summary:
    metrics = {m: 0.5 for m in TASK_METRICS["rpe"]}
    return Summary(
        path=path, dataset=dataset, task="rpe", extractor="superpoint", method=method, matcher="MNN",
        representation="voxel", losses="", teacher_source="trained", student_source="lfd", matcher_source="",
        run_id="r", failures="", count_failures="False", train_dt_ms=None, infer_dt_ms=None, num_items=6,
        num_ok=6, metrics=metrics,
    )  # fmt: skip


def test_the_rig_table_sits_beside_the_papers_rows_and_refuses_other_datasets(tmp_path):
    rows = [_summary("evimo2", m, tmp_path / f"{m}.csv") for m in ("Ours", "HyperE2VID")]
    df = write_table("evimo2", rows, tmp_path / "t.csv", tmp_path / "t.md", tmp_path / "t.runs.csv")
    assert df["method"].tolist() == ["HyperE2VID", "Ours"]
    assert df["rpe_auc@20_paper"].tolist() == [13.54, 21.03] and "rpe_inlier" in df
    note = (tmp_path / "t.md").read_text()
    assert "LightGlue" in note and "avg_pose_error" in note
    other = _summary("mvsec", "Ours", tmp_path / "mvsec.csv")
    with pytest.raises(DataError, match="dataset is 'mvsec', table 'evimo2' is on 'evimo2'") as err:
        build_table("evimo2", [other])
    assert "\n" not in str(err.value) and str(err.value).startswith(str(other.path))


def test_an_rgb_file_without_extrinsics_is_refused_in_one_line(rig):
    with pytest.raises(DataError) as err:
        read_extrinsics(rig["event"])
    assert str(err.value) == f"{rig['event']}: not a rig RGB sequence (no attribute 'T_rgb_event')"


@pytest.mark.parametrize(
    ("key", "value", "named"),
    [
        ("synthetic.rgb.scale", 0.5, "evimo2.synthetic.rgb.scale"),
        ("synthetic.rgb.position_m", [0.06, 0.0], "evimo2.synthetic.rgb.position_m"),
        ("extractors", ["sift"], "evimo2.extractors.0"),
        ("num_pairs", 0, "evimo2.num_pairs"),
    ],
)
def test_a_bad_rig_config_value_is_one_line(key, value, named):
    config = yaml.safe_load((ROOT / "config.yaml").read_text())
    resolve(config, SCHEMA)
    bad = copy.deepcopy(config)
    *parents, leaf = key.split(".")
    node = bad["evimo2"]
    for part in parents:
        node = node[part]
    node[leaf] = value
    with pytest.raises(ConfigError) as err:
        resolve(bad, SCHEMA)
    assert "\n" not in str(err.value) and f"'{named}'" in str(err.value), str(err.value)


def test_rig_lightglue_pairs_match_each_event_pixel_to_where_the_extrinsics_put_it(rig):
    """The rig's LightGlue training pairs: event-camera keypoints against RGB keypoints of another size and
    intrinsics, labelled through both cameras' depth; the training batch keeps each side's size."""
    from einexus.data.rig import rig_geometry
    from einexus.steps.rig_lightglue import frame_depth
    from einexus.train.lightglue import _tensors
    from einexus.train.lightglue_data import IGNORE, View, labelled_pair, stack_pairs

    with Sequence.open(rig["event"]) as event, Sequence.open(rig["rgb"]) as rgb:
        g = rig_geometry(event, rgb)
        depth0, depth1 = frame_depth(event, 5), frame_depth(rgb, 5)
        px0 = grid_pixels(event.height, event.width, 3).astype(np.float64)
        px1, z1 = project(transform(g.T_rgb_event, unproject(depth0, g.K_event, px0)), g.K_rgb)
        inside = (
            np.isfinite(z1) & (px1 >= 0).all(1) & (px1[:, 0] < rgb.width - 1) & (px1[:, 1] < rgb.height - 1)
        )
        n = int(inside.sum())
        f0 = Features(
            (px0[inside] + 0.5).astype(np.float32), np.ones(n, np.float32), np.eye(n, dtype=np.float32)
        )
        f1 = Features(
            (np.floor(px1[inside]) + 0.5).astype(np.float32), np.ones(n, np.float32), f0.descriptors
        )
        rng = np.random.default_rng(0)
        pair = labelled_pair(
            View(f0, depth0, g.K_event), View(f1, depth1, g.K_rgb), g.T_rgb_event, n + 3, rng
        )
        sizes = (event.width, event.height), (rgb.width, rgb.height)
    kpts0, _, valid0, gt0, _, _, valid1, _ = pair
    assert valid0.sum() == valid1.sum() == n and (gt0[n:] == IGNORE).all()
    positive = gt0[:n] >= 0
    assert positive.mean() > 0.8 and (gt0[:n][positive] == np.flatnonzero(positive)).all()
    batch = _tensors(stack_pairs([pair, pair], *sizes), np.arange(2))
    assert batch["size0"].tolist() == [[40.0, 30.0]] * 2 and batch["size1"].tolist() == [[60.0, 45.0]] * 2
    assert kpts0.shape == (n + 3, 2)
