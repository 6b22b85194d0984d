"""Event extractor E_E: outputs shaped as its teacher's, paper parameter counts, score post-processing."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from einexus.errors import EinexusError
from einexus.models.checkpoints import OUTPUT_KEYS, ImageExtractor, count_parameters
from einexus.models.event_extractor import EventExtractor
from einexus.models.scores import logits_to_scores
from einexus.models.silk import SiLK
from einexus.models.superpoint import SuperPoint

PAPER_PARAMETERS = {"superpoint": 1.31e6, "silk": 1.10e6}
TEACHERS = {"superpoint": SuperPoint, "silk": SiLK}


class FakeDisk(ImageExtractor):
    """A DISK-like teacher: full-resolution score map and 128-d dense descriptors at stride 1."""

    name = "disk"
    descriptor_dim = 128
    stride = 1
    feature_channels = 64

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        b, _, h, w = image.shape
        logits = torch.zeros(b, 1, h, w)
        return {
            "features": torch.zeros(b, self.feature_channels, h, w),
            "scores": torch.sigmoid(logits),
            "descriptors": F.normalize(torch.ones(b, self.descriptor_dim, h, w), dim=1),
            "score_logits": logits,
        }


def teacher_of(kind: str) -> ImageExtractor:
    torch.manual_seed(0)
    return TEACHERS[kind]().eval().requires_grad_(False)


@pytest.mark.parametrize("kind", ["superpoint", "silk"])
@pytest.mark.parametrize("shape", [(1, 16, 64, 80), (2, 5, 48, 64), (1, 16, 37, 50)])
def test_student_outputs_match_teacher_shapes(kind: str, shape: tuple[int, int, int, int]) -> None:
    b, c, h, w = shape
    teacher = teacher_of(kind)
    student = EventExtractor.for_teacher(teacher, in_channels=c).eval()
    with torch.no_grad():
        out = student(torch.rand(shape))
        ref = teacher(torch.rand(b, 1, h, w))
    assert tuple(out) == OUTPUT_KEYS == tuple(ref)
    for key in OUTPUT_KEYS:
        assert out[key].shape == ref[key].shape, key
    assert out["scores"].shape == (b, 1, h, w)
    assert student.stride == teacher.stride and student.descriptor_dim == teacher.descriptor_dim
    assert torch.allclose(out["descriptors"].norm(dim=1), torch.ones(()), atol=1e-5)
    assert float(out["scores"].min()) >= 0.0 and float(out["scores"].max()) <= 1.0


def test_silk_student_keeps_full_resolution() -> None:
    student = EventExtractor.for_teacher(teacher_of("silk"), in_channels=16).eval()
    assert student.num_pools == 0 and student.score_channels == 1
    with torch.no_grad():
        out = student(torch.rand(2, 16, 48, 64))
    for key in OUTPUT_KEYS:
        assert out[key].shape[-2:] == (48, 64), key
    assert torch.allclose(out["scores"], torch.sigmoid(out["score_logits"]))


@pytest.mark.parametrize("kind", ["superpoint", "silk"])
def test_parameter_counts_near_paper(kind: str) -> None:
    student = EventExtractor.for_teacher(teacher_of(kind), in_channels=16)
    count = count_parameters(student)
    print(f"{student.name}: {count:,} parameters (paper {PAPER_PARAMETERS[kind] / 1e6:.2f} M)")
    assert abs(count - PAPER_PARAMETERS[kind]) <= 0.10 * PAPER_PARAMETERS[kind]
    # the authors' VGG layout gives exactly these counts for a 16-bin voxel grid
    assert count == {"superpoint": 1_312_707, "silk": 1_098_755}[kind]


def test_superpoint_student_cell_probabilities_sum_at_most_one() -> None:
    student = EventExtractor.for_teacher(teacher_of("superpoint"), in_channels=16).eval()
    with torch.no_grad():
        out = student(torch.rand(2, 16, 48, 64))
    cells = F.pixel_unshuffle(out["scores"], 8)  # [B, 64, H/8, W/8]: the 64 pixels of each cell
    cell_sum = cells.sum(dim=1)
    dustbin = F.softmax(out["score_logits"], dim=1)[:, -1]
    assert float(cell_sum.max()) <= 1.0 + 1e-5
    assert torch.allclose(cell_sum, 1.0 - dustbin, atol=1e-5)


@pytest.mark.parametrize("kind", ["superpoint", "silk"])
def test_score_rule_is_the_teachers(kind: str) -> None:
    """The student's logits -> scores rule reproduces the teacher's own scores from the teacher's logits."""
    teacher = teacher_of(kind)
    with torch.no_grad():
        ref = teacher(torch.rand(2, 1, 37, 50))
    scores = logits_to_scores(ref["score_logits"], teacher.stride, 37, 50)
    assert torch.allclose(scores, ref["scores"], atol=1e-6)


def test_generic_disk_like_teacher() -> None:
    teacher = FakeDisk()
    student = EventExtractor.for_teacher(teacher, in_channels=10).eval()
    assert (student.stride, student.score_channels, student.descriptor_dim) == (1, 1, 128)
    assert student.feat_channels == 64
    with torch.no_grad():
        out = student(torch.rand(1, 10, 24, 40))
        ref = teacher(torch.rand(1, 1, 24, 40))
    for key in OUTPUT_KEYS:
        assert out[key].shape == ref[key].shape, key


def test_unsupported_stride_and_bad_input_are_one_line_errors() -> None:
    class Stride3(FakeDisk):
        stride = 3

    with pytest.raises(EinexusError, match="stride 3"):
        EventExtractor.for_teacher(Stride3(), in_channels=16)
    student = EventExtractor.for_teacher(teacher_of("superpoint"), in_channels=16)
    with pytest.raises(EinexusError, match=r"\[B, 16, H, W\]"):
        student(torch.rand(1, 5, 32, 32))
    with pytest.raises(EinexusError, match="float"):
        student(torch.zeros(1, 16, 32, 32, dtype=torch.int64))


def test_student_is_trainable() -> None:
    student = EventExtractor.for_teacher(teacher_of("superpoint"), in_channels=5)
    out = student(torch.rand(2, 5, 32, 32))
    (out["scores"].sum() + out["descriptors"].sum() + out["features"].sum()).backward()
    grads = [p.grad for p in student.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
