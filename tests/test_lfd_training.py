"""Distillation end to end on tiny sequences: the teacher cache, a smoke training, and an exact resume."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_sequences import tiny_lfd_section, write_tiny_sequence

from einexus import tracking
from einexus.errors import EinexusError
from einexus.event_input import EventInput
from einexus.models.event_extractor import NO_DILATION, EventExtractor
from einexus.models.registry import load_image_extractor, new_image_extractor, save_image_extractor
from einexus.models.student_io import load_student
from einexus.steps.lfd import lfd_step, teacher_cache_step
from einexus.train.lfd import TrainParams, train_student, view_inputs
from einexus.train.lfd_data import read_teacher_cache
from einexus.train.views import warp_image, warp_mask

torch.set_num_threads(1)


def lfd_params(epochs: int = 2) -> dict:
    return {
        "seed": 0,
        "einexus_version": "test",
        "lfd": tiny_lfd_section(epochs),
        "evaluation": {"k": 32, "border": 4, "nms_radius": 4, "event_mask_quirk": False},
    }


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("lfd")
    mp = pytest.MonkeyPatch()
    mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
    tracking.init_tracking(root / "artifacts")
    seqs = [write_tiny_sequence(root / f"seq{k}.h5", f"seq{k}", seed=k) for k in range(2)]
    torch.manual_seed(0)
    teacher = new_image_extractor("superpoint")
    teacher.weights_source = "random-init:test"
    save_image_extractor(teacher, "superpoint", root / "superpoint.pt")
    cache = root / "cache.h5"
    teacher_cache_step(lfd_params(), root / "superpoint.pt", seqs, cache, root / "cache.run_id")
    yield root, seqs, cache
    mp.undo()


def test_teacher_cache_holds_what_the_teacher_sees(setup) -> None:
    root, _, cache_file = setup
    cache = read_teacher_cache(cache_file)
    assert cache.num_views == 24 and cache.crop == 24 and cache.stride == 8
    assert cache.targets["scores"].shape == (24, 1, 24, 24)
    assert cache.targets["descriptors"].shape == (24, 256, 3, 3)
    assert cache.weights_source == "random-init:test"
    # validation frames are the last usable one of each sequence, after the training frames and a gap
    assert len(cache.val_features) == 2
    assert cache.view_t.max() <= cache.val_t.min() - 0.2 + 1e-9
    assert (root / "cache.run_id").read_text().strip()


def test_an_extractors_own_crop_and_view_count_override_its_kinds(setup, tmp_path) -> None:
    # lfd.crop / lfd.views: {pooled, full_resolution} per kind, and an extractor's own entry before them
    root, seqs, _ = setup
    params = lfd_params()
    params["lfd"]["crop"]["superpoint"] = 32
    params["lfd"]["views"]["superpoint"] = 16
    params["lfd"]["crop"]["silk"] = 40  # another extractor's entry changes nothing for this one
    teacher_cache_step(params, root / "superpoint.pt", seqs, tmp_path / "c.h5", tmp_path / "c.run_id")
    cache = read_teacher_cache(tmp_path / "c.h5")
    assert (cache.crop, cache.num_views) == (32, 16)
    assert cache.targets["scores"].shape == (16, 1, 32, 32)


def _grey(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(image.astype(np.float32) / 255.0)[None, None]


@pytest.mark.parametrize("extractor", ["disk", "superpoint"])
def test_a_frame_teacher_sees_the_whole_rotated_frame(setup, tmp_path, extractor: str) -> None:
    # a view's targets are the teacher's outputs on the whole rotated frame at the view's pixels (cells for
    # SuperPoint's maps at 1/8), not its outputs on the crop alone
    from einexus.data.sequence import Sequence

    _, seqs, _ = setup
    torch.manual_seed(0)
    teacher = new_image_extractor(extractor)
    teacher.weights_source = "random-init:test"
    save_image_extractor(teacher, extractor, tmp_path / "teacher.pt")
    params = lfd_params()
    params["lfd"]["frame_teacher"] = {extractor: 5}
    teacher_cache_step(params, tmp_path / "teacher.pt", seqs, tmp_path / "c.h5", tmp_path / "c.run_id")
    cache = read_teacher_cache(tmp_path / "c.h5")
    _, teacher = load_image_extractor(tmp_path / "teacher.pt")
    crop, stride = cache.crop, teacher.stride
    views = params["lfd"]["views"]["full_resolution" if stride == 1 else "pooled"]
    assert cache.num_views == views and views % 5  # the last pass is cut short
    assert len(set(cache.view_image_index[:5].tolist())) == 1
    assert np.ptp(cache.affine[:5, :, :2], axis=0).max() < 1e-12  # one rotation per pass
    opened = [Sequence.open(p) for p in seqs]
    width, height = opened[0].width, opened[0].height
    for k in (0, 4, views - 1):
        A = cache.affine[k]
        linear = A[:, :2]
        cos, sin = abs(linear[0, 0]), abs(linear[0, 1])
        size = np.ceil(np.array([width * cos + height * sin, width * sin + height * cos]) / stride) * stride
        offset = size / 2.0 - linear @ np.array([width / 2.0, height / 2.0])
        x, y = np.round(offset - A[:, 2]).astype(int)
        image = opened[cache.view_sequence[k]].image(cache.view_image_index[k])
        canvas = warp_image(image, np.hstack([linear, offset[:, None]]), (int(size[0]), int(size[1])))
        with torch.inference_mode():
            whole, alone = teacher(_grey(canvas)), teacher(_grey(canvas[y : y + crop, x : x + crop]))
        at_view = {}
        for key in cache.targets:
            scale = canvas.shape[0] // whole[key].shape[-2]  # 1, or 8 for SuperPoint's cell maps
            at_view[key] = whole[key][0, :, y // scale :, x // scale :][:, : crop // scale, : crop // scale]
        for key, target in cache.targets.items():
            assert np.allclose(target[k].astype(np.float32), at_view[key].numpy(), rtol=2e-3, atol=1e-4), key
        descriptors = cache.targets["descriptors"][k].astype(np.float32)
        from_frame = np.abs(descriptors - at_view["descriptors"].numpy()).max()
        assert np.abs(descriptors - alone["descriptors"][0].numpy()).max() > 10 * from_frame
    for seq in opened:
        seq.close()


@pytest.mark.parametrize("frame_teacher", [{}, {"superpoint": 4}])
def test_crops_as_tall_as_the_frame_are_padded_without_events(setup, frame_teacher: dict) -> None:
    # the paper's case (256 px rotated crops on MVSEC's 260 rows) at the tiny sequences' 48 rows
    from einexus.data.sequence import Sequence

    root, seqs, _ = setup
    params = lfd_params()
    params["lfd"]["crop"]["pooled"] = 48
    params["lfd"]["frame_teacher"] = frame_teacher
    out = root / f"tall{len(frame_teacher)}.h5"
    teacher_cache_step(params, root / "superpoint.pt", seqs, out, root / f"tall{len(frame_teacher)}.run_id")
    cache = read_teacher_cache(out)
    assert cache.targets["scores"].shape == (24, 1, 48, 48)
    assert cache.targets["descriptors"].shape == (24, 256, 6, 6)
    opened = [Sequence.open(p) for p in seqs]
    _, masks = view_inputs(cache, opened, EventInput("voxel", 3, 200))
    inside = np.stack([warp_mask(np.ones((48, 64), bool), A, 48) for A in cache.affine])
    assert (~inside).any(axis=(1, 2)).sum() > 12  # most views are padded ...
    assert not (masks[:, 0] & ~inside).any()  # ... and their padding has no events
    assert masks[:, 0].any()
    for seq in opened:
        seq.close()


def _train(
    setup, checkpoint: Path, epochs: int = 2, stop_after: int | None = None, precision: str = "float32"
) -> EventExtractor:
    _, seqs, cache_file = setup
    from einexus.data.sequence import Sequence

    cache = read_teacher_cache(cache_file)
    event_input = EventInput("voxel", 3, 200)
    opened = [Sequence.open(p) for p in seqs]
    inputs, masks = view_inputs(cache, opened, event_input)
    for seq in opened:
        seq.close()
    params = TrainParams(("feats", "score", "desc"), epochs, 4, 1e-3, 1e-2, 2, 32, 4, 4, precision)
    torch.manual_seed(0)
    student = EventExtractor(3, stride=8, descriptor_dim=256, stage_channels=(8, 8, 16), detector_channels=16)
    losses: list[float] = []

    def log(rows):
        for step, row in rows:
            if "loss" in row:
                losses.append(row["loss"])
                if stop_after is not None and step >= stop_after:
                    raise KeyboardInterrupt  # a job killed right after a checkpoint was written

    train_student(student, cache, inputs, masks, params, 0, checkpoint, {"test": 1}, log, lambda: {})
    student.losses = losses
    return student


def test_smoke_training_lowers_the_loss(setup, tmp_path) -> None:
    student = _train(setup, tmp_path / "a.ckpt", epochs=6)
    first, last = np.mean(student.losses[:3]), np.mean(student.losses[-3:])
    assert last < 0.8 * first, (first, last)


def test_interrupted_training_resumes_to_the_same_weights(setup, tmp_path) -> None:
    straight = _train(setup, tmp_path / "straight.ckpt")
    with pytest.raises(KeyboardInterrupt):
        _train(setup, tmp_path / "resumed.ckpt", stop_after=6)
    resumed = _train(setup, tmp_path / "resumed.ckpt")
    assert len(resumed.losses) == len(straight.losses) - 6
    for (name, a), b in zip(straight.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def test_bfloat16_training_keeps_float32_weights_and_is_reproducible(setup, tmp_path) -> None:
    """Autocast lowers the arithmetic only: the weights stay float32, the loss falls, and two runs agree."""
    low = _train(setup, tmp_path / "low.ckpt", epochs=6, precision="bfloat16")
    again = _train(setup, tmp_path / "again.ckpt", epochs=6, precision="bfloat16")
    full = _train(setup, tmp_path / "full.ckpt", epochs=6)
    assert all(p.dtype == torch.float32 for p in low.parameters())
    assert np.mean(low.losses[-3:]) < 0.8 * np.mean(low.losses[:3])
    assert low.losses == again.losses
    assert low.losses != full.losses  # the steps did run in bfloat16
    assert np.allclose(low.losses[0], full.losses[0], rtol=2e-2)  # ... and are close to float32's


def test_lfd_step_writes_a_student_that_names_its_weights(setup) -> None:
    root, seqs, cache = setup
    out = root / "models" / "voxel_dt200_score+desc.pt"
    out.parent.mkdir()
    lfd_step(
        lfd_params(epochs=1),
        root / "superpoint.pt",
        cache,
        seqs,
        "voxel",
        200,
        "score+desc",
        out,
        root / "s.id",
    )
    student, info = load_student(out)
    assert info.losses == ("score", "desc") and info.dt_ms == 200 and info.representation == "voxel"
    assert info.teacher_source == "random-init:test"
    assert info.student_source.startswith("trained:einexus LFD, 6 steps")
    assert not out.with_name(out.name + ".ckpt").exists()  # a finished run leaves no checkpoint to resume
    assert student.stage_channels == (8, 8, 16)
    assert student.dilations == info.dilations == NO_DILATION  # superpoint is not in lfd.student.dilations


def test_lfd_step_builds_and_records_the_configured_dilations(setup) -> None:
    root, seqs, cache = setup
    params = lfd_params(epochs=1)
    params["lfd"]["student"]["dilations"] = {"superpoint": [[1, 2], [1, 1], [2, 4], [8, 2]]}
    out = root / "dilated" / "voxel_dt200_score.pt"
    out.parent.mkdir()
    lfd_step(params, root / "superpoint.pt", cache, seqs, "voxel", 200, "score", out, root / "d.id")
    student, info = load_student(out)
    assert info.dilations == student.dilations == ((1, 2), (1, 1), (2, 4), (8, 2))
    assert [block[0].dilation[0] for stage in student.stages for block in stage] == [1, 2, 1, 1, 2, 4, 8, 2]


def test_lfd_step_can_start_the_student_from_its_teacher(setup) -> None:
    root, seqs, cache = setup
    params = lfd_params(epochs=1)
    params["lfd"]["student"]["init"] = {"superpoint": "teacher"}
    out = root / "from_teacher" / "voxel_dt200_feats+score+desc.pt"
    out.parent.mkdir()
    lfd_step(
        params, root / "superpoint.pt", cache, seqs, "voxel", 200, "feats+score+desc", out, root / "t.id"
    )
    student, info = load_student(out)
    _, teacher = load_image_extractor(root / "superpoint.pt")
    assert info.init == "teacher" and type(student) is type(teacher) and student.input_channels == 3
    assert info.student_source.startswith("trained:einexus LFD from the teacher's weights, 6 steps")
    trained = dict(student.named_parameters())
    # only the input conv changed shape; the rest started from the teacher and was trained from there
    assert trained["conv1a.weight"].shape == (64, 3, 3, 3)
    for name, value in teacher.named_parameters():
        if name != "conv1a.weight":
            assert trained[name].shape == value.shape, name
    moved = (trained["convDb.weight"] - teacher.convDb.weight).abs().max()
    assert 0 < moved < 0.1  # trained from where it started


def test_a_teacher_initialised_student_trains_at_the_finetune_lr(setup) -> None:
    root, seqs, cache = setup
    params = lfd_params(epochs=1)
    params["lfd"]["student"].update(init="teacher", finetune_lr=1e-7)  # lfd.lr (1e-3) would move it further
    out = root / "slow" / "voxel_dt200_feats+score+desc.pt"
    out.parent.mkdir()
    lfd_step(
        params, root / "superpoint.pt", cache, seqs, "voxel", 200, "feats+score+desc", out, root / "l.id"
    )
    student, _ = load_student(out)
    _, teacher = load_image_extractor(root / "superpoint.pt")
    moved = (student.convDb.weight - teacher.convDb.weight).abs().max()
    assert moved < 1e-5, moved  # 6 AdamW steps of at most ~lr each


def test_a_cache_from_other_sequences_or_an_unknown_loss_set_is_refused(setup) -> None:
    root, seqs, cache = setup
    with pytest.raises(EinexusError, match="unknown loss set"):
        lfd_step(
            lfd_params(),
            root / "superpoint.pt",
            cache,
            seqs,
            "voxel",
            200,
            "feats",
            root / "x.pt",
            root / "x",
        )
    with pytest.raises(EinexusError, match="teacher cache was built from"):
        lfd_step(
            lfd_params(),
            root / "superpoint.pt",
            cache,
            seqs[::-1],
            "voxel",
            200,
            "score",
            root / "y.pt",
            root / "y",
        )


def test_a_student_trained_in_bfloat16_says_so_in_its_weights_label(setup) -> None:
    root, seqs, cache = setup
    params = lfd_params(epochs=1)
    params["lfd"]["precision"] = {"superpoint": "bfloat16"}
    out = root / "models_bf16" / "voxel_dt200_feats+score+desc.pt"
    out.parent.mkdir()
    lfd_step(
        params, root / "superpoint.pt", cache, seqs, "voxel", 200, "feats+score+desc", out, root / "b.id"
    )
    _, info = load_student(out)
    assert info.student_source.startswith("trained:einexus LFD, 6 steps in bfloat16, seed 0")
