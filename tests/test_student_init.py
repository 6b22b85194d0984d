"""Students that start from their teacher: the widened input conv, the init setting, the student file."""

from __future__ import annotations

import pytest
import torch

from einexus.errors import DataError, EinexusError
from einexus.models.event_extractor import DETECTOR_CHANNELS, NO_DILATION, STAGE_CHANNELS
from einexus.models.registry import new_image_extractor
from einexus.models.student_init import student_init, teacher_student
from einexus.models.student_io import StudentInfo, load_student, save_student

torch.set_num_threads(1)
BINS = 5


def _teacher(name: str) -> torch.nn.Module:
    torch.manual_seed(0)
    teacher = new_image_extractor(name)
    teacher.eval()
    teacher.requires_grad_(False)
    return teacher


@pytest.mark.parametrize("name", ["superpoint", "silk", "disk"])
def test_a_widened_teacher_on_equal_bins_computes_the_teacher_on_that_image(name: str) -> None:
    teacher = _teacher(name)
    student = teacher_student(teacher, BINS)
    student.eval()
    image = torch.rand(1, 1, 40, 48)
    with torch.no_grad():
        expected = teacher(image)
        got = student(image.expand(-1, BINS, -1, -1).contiguous())
    for key, value in expected.items():
        assert got[key].shape == value.shape, key
        torch.testing.assert_close(got[key], value, rtol=1e-4, atol=1e-4, msg=key)


@pytest.mark.parametrize("name", ["superpoint", "silk", "disk"])
def test_each_bin_gets_an_equal_share_of_the_grey_kernel(name: str) -> None:
    teacher = _teacher(name)
    grey = teacher.input_conv().weight.sum(dim=1)
    student = teacher_student(teacher, BINS)
    widened = student.input_conv().weight
    assert widened.shape[1] == BINS and student.input_channels == BINS
    for b in range(BINS):
        torch.testing.assert_close(widened[:, b], grey / BINS)


def test_the_copy_trains_and_the_teacher_stays_frozen() -> None:
    teacher = _teacher("superpoint")
    before = {k: v.clone() for k, v in teacher.state_dict().items()}
    student = teacher_student(teacher, BINS)
    assert student.training and all(p.requires_grad for p in student.parameters())
    assert not any(p.requires_grad for p in teacher.parameters()) and teacher.input_channels == 1
    student(torch.rand(2, BINS, 32, 32))["descriptors"].sum().backward()
    torch.optim.SGD(student.parameters(), lr=1.0).step()
    for key, value in teacher.state_dict().items():
        assert torch.equal(value, before[key]), key
    with pytest.raises(EinexusError, match=r"expected a grey image tensor \[B, 1, H, W\]"):
        teacher(torch.rand(1, BINS, 32, 32))
    with pytest.raises(EinexusError, match=rf"expected an event tensor \[B, {BINS}, H, W\]"):
        student(torch.rand(1, 1, 32, 32))


def test_the_init_setting_is_one_value_or_one_per_extractor() -> None:
    assert student_init("teacher", "silk") == "teacher"
    assert student_init({"disk": "teacher"}, "disk") == "teacher"
    assert student_init({"disk": "teacher"}, "silk") == "random"
    with pytest.raises(EinexusError, match="lfd.student.init: 'copy' for silk"):
        student_init({"silk": "copy"}, "silk")


def _info(name: str, **change) -> StudentInfo:
    teacher = new_image_extractor(name)
    fields = dict(
        extractor=name,
        teacher_source="random-init:test",
        student_source="trained:test",
        representation="voxel",
        num_bins=BINS,
        dt_ms=400,
        losses=("feats", "score", "desc"),
        stride=teacher.stride,
        descriptor_dim=teacher.descriptor_dim,
        feat_channels=teacher.feature_channels,
        detector_channels=DETECTOR_CHANNELS,
        stage_channels=STAGE_CHANNELS,
        dilations=NO_DILATION,
        init="teacher",
    )
    return StudentInfo(**{**fields, **change})


@pytest.mark.parametrize("name", ["silk", "disk"])
def test_a_teacher_initialised_student_file_rebuilds_the_same_net(tmp_path, name: str) -> None:
    student = teacher_student(_teacher(name), BINS)
    with torch.no_grad():
        for p in student.parameters():
            p.add_(0.01 * torch.randn_like(p))  # as if trained: not the teacher's weights any more
    student.eval()
    save_student(student, _info(name), tmp_path / "s.pt")
    loaded, info = load_student(tmp_path / "s.pt")
    assert info.init == "teacher" and type(loaded) is type(student) and not loaded.training
    events = torch.randn(1, BINS, 36, 44)
    with torch.no_grad():
        torch.testing.assert_close(loaded(events)["descriptors"], student(events)["descriptors"])


def test_a_student_file_whose_init_does_not_fit_its_weights_is_one_line(tmp_path) -> None:
    student = teacher_student(_teacher("superpoint"), BINS)
    save_student(student, _info("superpoint", init="random"), tmp_path / "s.pt")
    with pytest.raises(DataError, match="weights do not fit the recorded architecture"):
        load_student(tmp_path / "s.pt")
    save_student(student, _info("superpoint", init="copy"), tmp_path / "t.pt")
    with pytest.raises(DataError, match="bad recorded architecture \\(unknown student init 'copy'\\)"):
        load_student(tmp_path / "t.pt")
