"""Event extractor E_E: outputs shaped as its teacher's, paper parameter counts, score post-processing,
dilated convs (receptive field) and the student file that records them."""

from __future__ import annotations

from dataclasses import asdict, replace

import pytest
import torch
import torch.nn.functional as F

from einexus.errors import DataError, EinexusError
from einexus.models.checkpoints import OUTPUT_KEYS, ImageExtractor, count_parameters
from einexus.models.event_extractor import NO_DILATION, EventExtractor
from einexus.models.scores import logits_to_scores
from einexus.models.silk import SiLK
from einexus.models.student_io import FILE_FORMAT, StudentInfo, load_student, save_student
from einexus.models.superpoint import SuperPoint

PAPER_PARAMETERS = {"superpoint": 1.31e6, "silk": 1.10e6}
TEACHERS = {"superpoint": SuperPoint, "silk": SiLK}
DISK_DILATIONS = ((1, 1), (1, 1), (2, 4), (8, 2))  # config.yaml lfd.student.dilations.disk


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


# ---------------------------------------------------------------- dilated convs


def narrow_student(dilations=None, stride: int = 1, in_channels: int = 3) -> EventExtractor:
    torch.manual_seed(0)
    return EventExtractor(
        in_channels,
        stride=stride,
        descriptor_dim=16,
        feat_channels=16,
        detector_channels=8,
        name="event-disk",
        stage_channels=(8, 8, 16),
        dilations=dilations,
    )


@pytest.mark.parametrize("shape", [(1, 10, 24, 40), (2, 10, 37, 50)])
def test_dilated_disk_student_keeps_output_shapes(shape: tuple[int, int, int, int]) -> None:
    b, c, h, w = shape
    teacher = FakeDisk()
    plain = EventExtractor.for_teacher(teacher, in_channels=c).eval()
    student = EventExtractor.for_teacher(teacher, in_channels=c, dilations=DISK_DILATIONS).eval()
    assert student.dilations == DISK_DILATIONS and plain.dilations == NO_DILATION
    convs = [block[0] for stage in student.stages for block in stage]
    assert [conv.dilation[0] for conv in convs] == [1, 1, 1, 1, 2, 4, 8, 2]
    assert all(conv.padding == conv.dilation for conv in convs)
    assert count_parameters(student) == count_parameters(plain)  # the same weights, only spread out
    with torch.no_grad():
        out = student(torch.rand(shape))
        ref = teacher(torch.rand(b, 1, h, w))
    for key in OUTPUT_KEYS:
        assert out[key].shape == ref[key].shape, key
        assert out[key].shape[-2:] == (h, w), key


def test_dilated_pooled_student_keeps_output_shapes() -> None:
    teacher = teacher_of("superpoint")
    student = EventExtractor.for_teacher(teacher, in_channels=5, dilations=DISK_DILATIONS).eval()
    with torch.no_grad():
        out = student(torch.rand(1, 5, 37, 50))
        ref = teacher(torch.rand(1, 1, 37, 50))
    for key in OUTPUT_KEYS:
        assert out[key].shape == ref[key].shape, key


def receptive_field(student: EventExtractor, size: int = 64) -> tuple[int, int, torch.Tensor]:
    """Height and width of the input pixels the centre output pixel depends on, and that window's mask:
    where the gradient of the centre's score logit plus descriptor (all channels) is non-zero."""
    student = student.double().eval()
    events = torch.rand(1, student.in_channels, size, size, dtype=torch.float64, requires_grad=True)
    out = student(events)
    centre = size // 2
    target = out["score_logits"][0, :, centre, centre].sum() + out["descriptors"][0, :, centre, centre].sum()
    (grad,) = torch.autograd.grad(target, events)
    nonzero = grad[0].abs().sum(dim=0) > 0
    rows = torch.nonzero(nonzero.any(dim=1)).flatten()
    cols = torch.nonzero(nonzero.any(dim=0)).flatten()
    assert int(rows[0] + rows[-1]) == 2 * centre == int(cols[0] + cols[-1])  # centred on the pixel
    window = nonzero[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    return int(rows[-1] - rows[0] + 1), int(cols[-1] - cols[0] + 1), window


@pytest.mark.parametrize(("dilations", "expected"), [(None, 19), (DISK_DILATIONS, 43)])
def test_dilation_widens_the_receptive_field(dilations, expected: int) -> None:
    height, width, window = receptive_field(narrow_student(dilations))
    print(f"dilations {dilations}: receptive field {height}x{width} px")
    assert (height, width) == (expected, expected)
    assert bool(window.all())  # dense: these dilations leave no holes in the window


def test_student_file_keeps_dilations(tmp_path) -> None:
    student = EventExtractor.for_teacher(FakeDisk(), in_channels=4, dilations=DISK_DILATIONS)
    student.train()
    with torch.no_grad():
        student(torch.rand(2, 4, 24, 24))  # move the BatchNorm statistics off their defaults
    student.eval()
    info = student_info(student)
    save_student(student, info, tmp_path / "student.pt")
    loaded, loaded_info = load_student(tmp_path / "student.pt")
    assert loaded_info == info and loaded_info.dilations == DISK_DILATIONS
    assert loaded.dilations == DISK_DILATIONS
    events = torch.rand(1, 4, 40, 40)
    with torch.no_grad():
        before, after = student(events), loaded(events)
        undilated = replace(info, dilations=NO_DILATION).build()
        undilated.load_state_dict(student.state_dict())
        plain = undilated.eval()(events)
    for key in OUTPUT_KEYS:
        assert torch.equal(before[key], after[key]), key
    assert not torch.allclose(plain["descriptors"], after["descriptors"])  # the same weights, another net


def test_student_file_without_dilations_loads_undilated(tmp_path) -> None:
    """A file written before dilations were recorded: its student had none."""
    student = EventExtractor.for_teacher(FakeDisk(), in_channels=4).eval()
    old_info = asdict(student_info(student))
    del old_info["dilations"]
    torch.save({"format": FILE_FORMAT, "model": student.state_dict(), "info": old_info}, tmp_path / "old.pt")
    loaded, info = load_student(tmp_path / "old.pt")
    assert info.dilations == NO_DILATION == loaded.dilations
    assert all(block[0].dilation == (1, 1) for stage in loaded.stages for block in stage)
    events = torch.rand(1, 4, 24, 24)
    with torch.no_grad():
        assert torch.equal(student(events)["descriptors"], loaded(events)["descriptors"])


def student_info(student: EventExtractor) -> StudentInfo:
    return StudentInfo(
        extractor="disk",
        teacher_source="test:disk",
        student_source="trained:unit test",
        representation="voxel",
        num_bins=student.in_channels,
        dt_ms=100,
        losses=("feats", "score", "desc"),
        stride=student.stride,
        descriptor_dim=student.descriptor_dim,
        feat_channels=student.feat_channels,
        detector_channels=student.detector_channels,
        stage_channels=student.stage_channels,
        dilations=student.dilations,
    )


BAD_DILATIONS = [
    ((1, 1), (1, 1), (2, 4)),  # a stage short
    ((1, 1), (1, 1), (2, 4), (8, 2), (1, 1)),  # a stage too many
    ((1, 1), (1, 1), (2, 4), (8,)),  # one conv short
    ((1, 1), (1, 1), (2, 4), (8, 0)),
    ((1, 1), (1, 1), (2, -4), (8, 2)),
    ((1, 1), (1, 1), (2, 4), (8, 2.0)),
    ((True, 1), (1, 1), (2, 4), (8, 2)),
    "1124",
    2,
]


@pytest.mark.parametrize("dilations", BAD_DILATIONS)
def test_bad_dilations_are_one_line_errors(dilations) -> None:
    with pytest.raises(EinexusError, match="event-disk: dilations need one pair") as err:
        EventExtractor.for_teacher(FakeDisk(), in_channels=4, dilations=dilations)
    assert "\n" not in str(err.value)


def test_student_file_with_bad_dilations_is_one_line_data_error(tmp_path) -> None:
    student = EventExtractor.for_teacher(FakeDisk(), in_channels=4)
    info = asdict(student_info(student)) | {"dilations": [[1, 1], [1, 1], [2, 4], [8, 0]]}
    torch.save({"format": FILE_FORMAT, "model": student.state_dict(), "info": info}, tmp_path / "bad.pt")
    with pytest.raises(DataError, match="bad.pt: bad recorded architecture .*dilations need") as err:
        load_student(tmp_path / "bad.pt")
    assert "\n" not in str(err.value)
