"""The student's detector starts at the teacher's logit statistics (train.score_prior)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from einexus.errors import EinexusError
from einexus.models.event_extractor import EventExtractor
from einexus.models.scores import logits_to_scores
from einexus.train.score_prior import cell_mask, logit_statistics, teacher_logits


@pytest.mark.parametrize("stride", [1, 8])
def test_teacher_logits_give_back_the_scores(stride: int) -> None:
    torch.manual_seed(0)
    channels = 1 if stride == 1 else stride * stride + 1
    logits = 2.0 * torch.randn(3, channels, 4, 5)
    scores = logits_to_scores(logits, stride, 4 * stride, 5 * stride).numpy()
    recovered = torch.from_numpy(teacher_logits(scores, stride))
    again = logits_to_scores(recovered, stride, 4 * stride, 5 * stride).numpy()
    np.testing.assert_allclose(again, scores, atol=1e-6)


def test_cells_with_one_event_pixel_count() -> None:
    masks = np.zeros((1, 1, 16, 16), dtype=bool)
    masks[0, 0, 9, 2] = True
    cells = cell_mask(masks, 8)
    assert cells.shape == (1, 1, 2, 2)
    assert cells[0, 0].tolist() == [[False, False], [True, False]]


def test_statistics_are_taken_over_event_pixels_only() -> None:
    scores = np.full((2, 1, 4, 4), 0.5, dtype=np.float16)
    scores[0, 0, :2] = 0.9  # the event pixels: logit log(9) ~ 2.197
    masks = np.zeros_like(scores, dtype=bool)
    masks[0, 0, :2] = True
    mean, std = logit_statistics(scores, masks, 1)
    assert mean == pytest.approx([np.log(9.0)], abs=2e-3)  # float16 0.9 is 0.89990
    assert std[0] < 1e-3
    mean, std = logit_statistics(scores, np.zeros_like(masks), 1)  # no event anywhere: defaults
    assert mean.tolist() == [0.0] and std.tolist() == [1.0]


def test_a_fresh_student_produces_the_set_statistics() -> None:
    torch.manual_seed(0)
    student = EventExtractor(
        in_channels=2,
        stride=8,
        descriptor_dim=8,
        feat_channels=8,
        detector_channels=8,
        stage_channels=(4, 4, 8),
    )
    mean = np.linspace(-3.0, 1.0, 65)
    std = np.linspace(0.5, 2.0, 65)
    student.set_score_statistics(mean, std)
    student.train()  # batch statistics: the final BatchNorm's output has exactly its shift and scale
    logits = student(torch.randn(4, 2, 32, 32))["score_logits"].detach()
    np.testing.assert_allclose(logits.mean(dim=(0, 2, 3)).numpy(), mean, atol=1e-4)
    np.testing.assert_allclose(logits.std(dim=(0, 2, 3), unbiased=False).numpy(), std, rtol=1e-3)
    with pytest.raises(EinexusError, match="65 channels"):
        student.set_score_statistics(mean[:3], std[:3])


def test_statistics_do_not_depend_on_the_chunking() -> None:
    rng = np.random.default_rng(0)
    scores = (rng.random((7, 1, 16, 16)) / 80).astype(np.float16)
    masks = rng.random((7, 1, 16, 16)) < 0.3
    whole = logit_statistics(scores, masks, 8, chunk=100)
    for chunk in (1, 3):
        for a, b in zip(whole, logit_statistics(scores, masks, 8, chunk=chunk), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    logits = teacher_logits(scores, 8)  # against the direct formula
    keep = cell_mask(masks, 8)[:, 0]
    picked = logits.transpose(1, 0, 2, 3)[:, keep]
    np.testing.assert_allclose(whole[0], picked.mean(axis=1), rtol=1e-9)
    np.testing.assert_allclose(whole[1], picked.std(axis=1), rtol=1e-6)
