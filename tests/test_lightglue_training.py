"""LightGlue's training data (pair selection, padding, labels) and its resumable training loop."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from einexus.errors import EinexusError
from einexus.features import Features
from einexus.geometry import make_pose
from einexus.gt_matches import IGNORE, UNMATCHED
from einexus.models.lightglue import new_lightglue
from einexus.pairs_file import POSE_COLUMNS
from einexus.train.lightglue import LightGlueParams, match_precision_recall, train_lightglue
from einexus.train.lightglue_data import PairSet, build_pair_set, pad_features, select_training_pairs

torch.set_num_threads(1)
W, H = 160, 120
K = np.array([[200.0, 0.0, 80.0], [0.0, 200.0, 60.0], [0.0, 0.0, 1.0]])


def test_pairs_are_drawn_on_the_frame_grid_and_seeded():
    df = pd.DataFrame({"image0_index": np.arange(100), "image1_index": np.arange(100) + 6})
    picked = select_training_pairs(df, 10, 2, seed=0)
    assert (
        len(picked) == 10
        and (picked["image0_index"] % 2 == 0).all()
        and (picked["image1_index"] % 2 == 0).all()
    )
    pd.testing.assert_frame_equal(picked, select_training_pairs(df, 10, 2, seed=0))
    assert not picked.equals(select_training_pairs(df, 10, 2, seed=1))
    with pytest.raises(EinexusError, match="only 34 training pairs"):
        select_training_pairs(df, 40, 3, seed=0)


def test_padding_is_flagged_and_unit_norm():
    f = Features(
        np.array([[1.5, 2.5], [3.5, 4.5]], np.float32), np.ones(2, np.float32), np.eye(2, 8, dtype=np.float32)
    )
    kpts, desc, valid = pad_features(f, 5, W, H, np.random.default_rng(0))
    assert valid.tolist() == [True, True, False, False, False]
    np.testing.assert_array_equal(kpts[:2], f.keypoints)
    assert (kpts[2:, 0] < W).all() and (kpts[2:, 1] < H).all()
    np.testing.assert_allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-6)
    kpts, _, valid = pad_features(f, 1, W, H, np.random.default_rng(0))  # more than k: the first k
    assert valid.tolist() == [True] and kpts.tolist() == [[1.5, 2.5]]


class FlatWorld:
    """A sequence that sees a plane 2 m away from every view."""

    width, height, K = W, H, K

    def depth(self, view: int) -> np.ndarray:
        return np.full((H, W), 2.0)


def test_labels_follow_the_ground_truth_and_padding_is_ignored():
    pixels = np.array([[40.0, 30.0], [100.0, 60.0], [120.0, 90.0]])
    desc = np.eye(3, 4, dtype=np.float32)
    side0 = lambda s, i: Features((pixels + 0.5).astype(np.float32), np.ones(3, np.float32), desc)  # noqa: E731
    # view 1 moved 0.1 m: 10 px to the left; its last keypoint has no twin
    shifted = np.array([[30.0, 30.0], [90.0, 60.0], [10.0, 10.0]])
    side1 = lambda s, i: Features((shifted + 0.5).astype(np.float32), np.ones(3, np.float32), desc)  # noqa: E731
    T = make_pose(np.eye(3), np.array([-0.1, 0.0, 0.0]))
    row = {"sequence": "flat", "view0": 0, "view1": 2, "image0_index": 0, "image1_index": 2}
    row |= dict(zip(POSE_COLUMNS, T.ravel(), strict=True))
    pairs = build_pair_set(pd.DataFrame([row]), side0, side1, {"flat": FlatWorld()}, k=5, seed=0)
    assert pairs.gt0[0].tolist() == [0, 1, UNMATCHED, IGNORE, IGNORE]
    assert pairs.gt1[0].tolist() == [0, 1, UNMATCHED, IGNORE, IGNORE]
    assert pairs.valid0[0].tolist() == [True] * 3 + [False] * 2 and pairs.size0 == pairs.size1 == (W, H)


def synthetic_pairs(num: int, k: int = 24, dim: int = 32, seed: int = 0) -> PairSet:
    """Pairs whose view-1 keypoints are a permutation of view 0's with noisy copies of their descriptors."""
    rng = np.random.default_rng(seed)
    fields = {f: [] for f in ("kpts0", "desc0", "valid0", "gt0", "kpts1", "desc1", "valid1", "gt1")}
    for _ in range(num):
        kpts0 = rng.uniform([0, 0], [W, H], (k, 2)).astype(np.float32)
        perm = rng.permutation(k)
        desc0 = rng.normal(size=(k, dim)).astype(np.float32)
        desc0 /= np.linalg.norm(desc0, axis=1, keepdims=True)
        desc1 = desc0[perm] + 0.05 * rng.normal(size=(k, dim)).astype(np.float32)
        desc1 /= np.linalg.norm(desc1, axis=1, keepdims=True)
        values = (
            kpts0,
            desc0,
            np.ones(k, bool),
            np.argsort(perm),
            kpts0[perm] + 1.0,
            desc1,
            np.ones(k, bool),
            perm,
        )
        for f, v in zip(fields, values, strict=True):
            fields[f].append(v)
    return PairSet(**{f: np.stack(v) for f, v in fields.items()}, size0=(W, H), size1=(W, H))


class Interrupt(Exception):
    pass


def run(path, stop_after: int | None = None):
    torch.manual_seed(0)
    model = new_lightglue(32)
    logged = []

    def log(entries):
        logged.extend(entries)
        if stop_after is not None and entries and entries[-1][0] >= stop_after:
            raise Interrupt

    params = LightGlueParams(steps=6, batch=2, lr=1e-3, checkpoint_every=3, val_every=3)
    metrics = train_lightglue(
        model, synthetic_pairs(6), synthetic_pairs(2, seed=9), params, 0, path, {"t": 1}, log
    )
    return model, metrics, logged


def test_training_lowers_the_loss_and_resumes_to_the_same_weights(tmp_path):
    straight, metrics, logged = run(tmp_path / "a.ckpt")
    losses = [m["loss"] for _, m in logged if "loss" in m]
    assert len(losses) == 6 and losses[-1] < losses[0]
    assert {"val_precision", "val_recall"} <= set(metrics)
    with pytest.raises(Interrupt):
        run(tmp_path / "b.ckpt", stop_after=3)
    resumed, _, logged_after = run(tmp_path / "b.ckpt")
    assert [s for s, m in logged_after if "loss" in m] == [4, 5, 6]
    for (name, a), b in zip(straight.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def test_precision_and_recall_count_only_labelled_real_keypoints():
    pairs = synthetic_pairs(1, k=8)
    model = new_lightglue(32)
    metrics = match_precision_recall(model, pairs)
    assert 0.0 <= metrics["val_precision"] <= 1.0 and 0.0 <= metrics["val_recall"] <= 1.0
    none_labelled = PairSet(**{**pairs.__dict__, "gt0": np.full_like(pairs.gt0, IGNORE)})
    assert match_precision_recall(model, none_labelled) == {"val_precision": 0.0, "val_recall": 0.0}
