"""Local Feature Distillation losses: masking, hand-computed values, switches, gradients, a smoke training."""

from __future__ import annotations

import math
import time

import pytest
import torch
import torch.nn.functional as F

from einexus.models.event_extractor import EventExtractor
from einexus.models.silk import SiLK
from einexus.models.superpoint import SuperPoint
from einexus.train.losses import (
    ABLATIONS,
    TERMS,
    descriptor_loss,
    feature_loss,
    lfd_loss,
    score_loss,
)


def outputs(kind: str, b: int = 2, h: int = 32, w: int = 40, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random but well-formed output dicts of a SuperPoint-like (stride 8) or SiLK-like (stride 1) net."""
    gen = torch.Generator().manual_seed(seed)
    stride, dim, channels = (8, 256, 65) if kind == "superpoint" else (1, 128, 1)
    hc, wc = -(-h // stride), -(-w // stride)
    return {
        "features": torch.randn(b, 128, hc, wc, generator=gen),
        "scores": torch.rand(b, 1, h, w, generator=gen),
        "descriptors": F.normalize(torch.randn(b, dim, hc, wc, generator=gen), dim=1),
        "score_logits": torch.randn(b, channels, hc, wc, generator=gen),
    }


def random_mask(b: int = 2, h: int = 32, w: int = 40, seed: int = 1) -> torch.Tensor:
    return torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(seed)) < 0.3


def clone(out: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {key: value.clone() for key, value in out.items()}


@pytest.mark.parametrize("kind", ["superpoint", "silk"])
def test_zero_when_student_equals_teacher(kind: str) -> None:
    teacher = outputs(kind)
    total, parts = lfd_loss(clone(teacher), teacher, random_mask())
    assert set(parts) == set(TERMS)
    assert float(total) == 0.0
    assert all(float(value) == 0.0 for value in parts.values())


@pytest.mark.parametrize("kind", ["superpoint", "silk"])
def test_masked_terms_ignore_pixels_outside_the_mask(kind: str) -> None:
    teacher, student = outputs(kind, seed=0), outputs(kind, seed=2)
    mask = torch.zeros(2, 1, 32, 40, dtype=torch.bool)
    mask[:, :, :16, :16] = random_mask(2, 16, 16)  # events only in the top-left 16x16 pixels
    _, before = lfd_loss(student, teacher, mask)

    changed = clone(student)
    changed["scores"][~mask] = torch.rand(int((~mask).sum()))
    if kind == "superpoint":
        # a coarse cell's bilinear footprint reaches 1.5 cells (12 px): cells from row/col 4 (px 28+) are
        # outside it
        changed["descriptors"][..., 4:, :] = F.normalize(torch.randn_like(changed["descriptors"][..., 4:, :]))
        changed["descriptors"][..., :, 4:] = F.normalize(torch.randn_like(changed["descriptors"][..., :, 4:]))
    else:
        noise = F.normalize(torch.randn_like(changed["descriptors"]), dim=1)
        changed["descriptors"] = torch.where(mask, changed["descriptors"], noise)
    changed["features"] = changed["features"] + 1.0
    _, after = lfd_loss(changed, teacher, mask)

    assert torch.equal(after["score"], before["score"])
    assert torch.allclose(after["desc"], before["desc"], rtol=0, atol=1e-6)
    assert float(after["feats"]) > float(before["feats"])  # features are distilled everywhere


def test_score_changes_inside_the_mask_do_count() -> None:
    teacher, student = outputs("silk"), outputs("silk", seed=2)
    mask = random_mask()
    changed = clone(student)
    changed["scores"][mask] = 1.0 - changed["scores"][mask]
    assert float(score_loss(changed["scores"], teacher["scores"], mask)) != pytest.approx(
        float(score_loss(student["scores"], teacher["scores"], mask))
    )


def test_hand_computed_score_loss() -> None:
    student = torch.tensor([[[[0.5, 0.0], [1.0, 0.3]]]])
    teacher = torch.zeros(1, 1, 2, 2)
    mask = torch.tensor([[[[True, False], [True, False]]]])
    # (0.5^2 + 1^2) / 2 masked pixels
    assert float(score_loss(student, teacher, mask)) == pytest.approx(0.625)


def test_hand_computed_descriptor_loss_full_resolution() -> None:
    # pixel 0: student (3,4)/5 vs teacher (1,0) -> |0.6-1| + |0.8-0| = 1.2; pixel 1: equal; pixel 2 unmasked
    student = torch.tensor([[[[3.0, 1.0, 0.0]], [[4.0, 0.0, 1.0]]]])  # [1, 2, 1, 3], not unit: normalised
    teacher = torch.tensor([[[[1.0, 1.0, 1.0]], [[0.0, 0.0, 0.0]]]])
    mask = torch.tensor([[[[True, True, False]]]])
    assert float(descriptor_loss(student, teacher, mask)) == pytest.approx((1.2 + 0.0) / 2)


def test_hand_computed_descriptor_loss_upsampled() -> None:
    # a 1x2 map at stride 2 -> 2x4 pixels; columns sample the cells at 0, 0.25, 0.75, 1 (align_corners=False)
    a, b = torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.0])
    student = torch.stack([a, b], dim=-1).reshape(1, 2, 1, 2)
    teacher = a.reshape(1, 2, 1, 1).expand(1, 2, 1, 2).clone()
    mask = torch.zeros(1, 1, 2, 4, dtype=torch.bool)
    mask[..., 0, :] = True
    r = math.sqrt(10.0)
    per_pixel = [0.0, 1 - 2 / r, 1 + 2 / r, 2.0]  # L1 of (1,0) vs (3,1)/r, (1,3)/r, (0,1)
    expected = sum(per_pixel) / 4
    assert float(descriptor_loss(student, teacher, mask)) == pytest.approx(expected)
    assert float(descriptor_loss(student, teacher, mask, stride=2)) == pytest.approx(expected)


def test_hand_computed_feature_loss_and_weighted_total() -> None:
    student = {
        "features": torch.tensor([[[[1.0, 2.0]]]]),
        "scores": torch.tensor([[[[0.5, 0.0], [1.0, 0.3]]]]),
        "descriptors": torch.tensor(
            [[[[1.0, 1.0], [1.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]]]]
        ),  # (1,0) everywhere
    }
    teacher = {
        "features": torch.zeros(1, 1, 1, 2),
        "scores": torch.zeros(1, 1, 2, 2),
        "descriptors": torch.tensor([[[[0.0, 1.0], [1.0, 1.0]], [[1.0, 0.0], [0.0, 0.0]]]]),  # (0,1) at (0,0)
    }
    mask = torch.tensor([[[[True, False], [True, False]]]])
    assert float(feature_loss(student["features"], teacher["features"])) == pytest.approx(2.5)
    # descriptors: pixel (0,0) (1,0) vs (0,1) -> L1 2; pixel (1,0) equal -> 0; mean 1
    total, parts = lfd_loss(student, teacher, mask, weights={"feats": 2.0, "score": 3.0, "desc": 0.5})
    assert float(parts["feats"]) == pytest.approx(2.5)
    assert float(parts["score"]) == pytest.approx(0.625)
    assert float(parts["desc"]) == pytest.approx(1.0)
    assert float(total) == pytest.approx(2.0 * 2.5 + 3.0 * 0.625 + 0.5 * 1.0)
    # weights may be partial: missing terms weigh 1
    total, _ = lfd_loss(student, teacher, mask, weights={"feats": 0.0})
    assert float(total) == pytest.approx(0.625 + 1.0)


@pytest.mark.parametrize("kind", ["superpoint", "silk"])
def test_empty_mask_gives_zero_masked_terms_not_nan(kind: str) -> None:
    teacher, student = outputs(kind), outputs(kind, seed=2)
    for value in student.values():
        value.requires_grad_(True)
    total, parts = lfd_loss(student, teacher, torch.zeros(2, 1, 32, 40, dtype=torch.bool))
    assert torch.isfinite(total)
    parts = {key: value.detach() for key, value in parts.items()}
    assert float(parts["score"]) == 0.0 and float(parts["desc"]) == 0.0
    assert float(parts["feats"]) > 0.0
    total.backward()
    assert all(torch.isfinite(value.grad).all() for value in student.values() if value.grad is not None)
    assert float(student["scores"].grad.abs().sum()) == 0.0


def test_disabled_terms_are_absent_from_the_total() -> None:
    teacher, student = outputs("superpoint"), outputs("superpoint", seed=2)
    mask = random_mask()
    _, full = lfd_loss(student, teacher, mask)
    for name, terms in ABLATIONS.items():
        total, parts = lfd_loss(student, teacher, mask, enabled=terms)
        assert set(parts) == set(terms), name
        assert float(total) == pytest.approx(sum(float(full[t]) for t in terms)), name
    # a disabled term is not even looked at: garbage features do not matter
    score_only, _ = lfd_loss(
        {**student, "features": torch.full((1,), float("nan"))}, teacher, mask, enabled=("score",)
    )
    assert float(score_only) == pytest.approx(float(full["score"]))


def test_bad_arguments() -> None:
    teacher, student = outputs("silk"), outputs("silk", seed=2)
    mask = random_mask()
    with pytest.raises(ValueError, match="unknown LFD term 'logits'"):
        lfd_loss(student, teacher, mask, enabled=("score", "logits"))
    with pytest.raises(ValueError, match="unknown LFD term 'scores'"):
        lfd_loss(student, teacher, mask, weights={"scores": 1.0})
    with pytest.raises(ValueError, match="no LFD term"):
        lfd_loss(student, teacher, mask, enabled=())
    with pytest.raises(ValueError, match="event mask"):
        lfd_loss(student, teacher, mask[..., :-1])
    with pytest.raises(ValueError, match="student shape"):
        lfd_loss(student, outputs("superpoint"), mask)


@pytest.mark.parametrize("kind", ["superpoint", "silk"])
def test_gradient_reaches_the_student_only(kind: str) -> None:
    torch.manual_seed(0)
    teacher_net = (SuperPoint if kind == "superpoint" else SiLK)().eval().requires_grad_(False)
    student = EventExtractor.for_teacher(teacher_net, in_channels=5)
    with torch.no_grad():
        teacher = teacher_net(torch.rand(2, 1, 16, 24))
    assert not any(value.requires_grad for value in teacher.values())
    total, _ = lfd_loss(student(torch.rand(2, 5, 16, 24)), teacher, random_mask(2, 16, 24))
    total.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in student.parameters())
    assert all(p.grad is None for p in teacher_net.parameters())

    # a teacher output that was not detached by the caller still receives no gradient
    leaky = {key: value.clone().requires_grad_(True) for key, value in teacher.items()}
    total, _ = lfd_loss(student(torch.rand(2, 5, 16, 24)), leaky, random_mask(2, 16, 24))
    total.backward()
    assert all(value.grad is None for value in leaky.values())


@pytest.fixture
def one_thread():
    """One intra-op thread: on a small shared CPU extra threads mostly contend, and CPU time stays honest."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_smoke_training_lowers_the_loss(one_thread) -> None:
    """20 AdamW steps (lr 1e-3) distilling a frozen random SuperPoint on one 16x32x32 voxel grid."""
    wall, cpu = time.perf_counter(), time.process_time()
    torch.manual_seed(0)
    teacher_net = SuperPoint().eval().requires_grad_(False)
    student = EventExtractor.for_teacher(teacher_net, in_channels=16)
    mask = torch.rand(1, 1, 32, 32) < 0.3  # pixels that saw an event
    events = torch.rand(1, 16, 32, 32) * (torch.rand(1, 16, 32, 32) < 0.5) * mask
    mask = (events != 0).any(dim=1, keepdim=True)
    with torch.no_grad():
        teacher = teacher_net(torch.rand(1, 1, 32, 32))
    optimizer = torch.optim.AdamW(student.parameters(), lr=1e-3)
    history = []
    for _ in range(20):
        total, _ = lfd_loss(student(events), teacher, mask)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        history.append(float(total.detach()))
    with torch.no_grad():
        final, _ = lfd_loss(student(events), teacher, mask)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"LFD smoke training: {history[0]:.4f} -> {float(final):.4f}, {wall:.2f} s wall, {cpu:.2f} s CPU")
    assert float(final) < 0.7 * history[0]
    assert cpu < 10.0  # CPU time of this process: wall time also counts other jobs on a shared machine


@pytest.mark.parametrize(("stride", "size"), [(8, (29, 43)), (4, (16, 20)), (1, (9, 11))])
def test_descriptor_loss_equals_dense_upsampling_of_the_whole_map(stride, size) -> None:
    # the loss samples only masked pixels; it must equal upsampling, cropping and normalising the whole map
    gen = torch.Generator().manual_seed(3)
    h, w = size
    coarse = (-(-h // stride), -(-w // stride))
    student = torch.randn(2, 16, *coarse, generator=gen, requires_grad=True)
    teacher = torch.randn(2, 16, *coarse, generator=gen)
    mask = torch.rand(2, 1, h, w, generator=gen) > 0.6

    def dense(d: torch.Tensor) -> torch.Tensor:
        up = F.interpolate(
            d, size=(coarse[0] * stride, coarse[1] * stride), mode="bilinear", align_corners=False
        )
        return F.normalize(up[..., :h, :w], dim=1)

    per_pixel = (dense(student) - dense(teacher)).abs().sum(dim=1, keepdim=True)
    expected = per_pixel[mask].sum() / mask.sum()
    got = descriptor_loss(student, teacher, mask, stride=stride)
    assert float(got.detach()) == pytest.approx(float(expected.detach()), rel=1e-5)
    (grad_got,) = torch.autograd.grad(got, student)
    (grad_expected,) = torch.autograd.grad(expected, student)
    assert torch.allclose(grad_got, grad_expected, atol=1e-6)
