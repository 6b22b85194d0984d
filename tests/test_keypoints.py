"""Keypoint post-processing on hand-made score maps whose answers are known in advance."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from einexus.models.keypoints import (
    detect,
    dilate_mask,
    nms,
    remove_borders,
    sample_descriptors,
    top_k,
)


def _kept(out: torch.Tensor) -> set[tuple[int, int]]:
    """(row, col) of the nonzero pixels of a single [H,W] map."""
    return {(int(r), int(c)) for r, c in torch.nonzero(out)}


def _greedy_nms(scores: torch.Tensor, radius: int) -> set[tuple[int, int]]:
    """Reference: visit positive pixels by descending score, keep one unless a kept one is within r."""
    flat = scores.flatten()
    order = torch.argsort(flat, descending=True, stable=True)
    w = scores.shape[1]
    kept: list[tuple[int, int]] = []
    for idx in order.tolist():
        if flat[idx] <= 0:
            break
        r, c = divmod(idx, w)
        if all(max(abs(r - kr), abs(c - kc)) > radius for kr, kc in kept):
            kept.append((r, c))
    return set(kept)


# --- remove_borders -----------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(2, 12, 15), (2, 1, 12, 15)])
def test_remove_borders_zeroes_exactly_the_border(shape):
    scores = torch.rand(shape) + 0.1  # strictly positive everywhere
    out = remove_borders(scores, border=3)
    assert out.shape == scores.shape
    inner = out[..., 3:-3, 3:-3]
    assert torch.equal(inner, scores[..., 3:-3, 3:-3])
    frame = torch.ones(shape[-2:], dtype=torch.bool)
    frame[3:-3, 3:-3] = False
    assert (out[..., frame] == 0).all()
    assert (scores > 0).all(), "input must not be modified in place"


def test_remove_borders_zero_and_oversized():
    scores = torch.rand(1, 6, 6) + 0.1
    assert torch.equal(remove_borders(scores, 0), scores)
    assert (remove_borders(scores, 3) == 0).all()


# --- nms ----------------------------------------------------------------------------------------


def test_nms_two_peaks_three_px_apart():
    scores = torch.zeros(1, 21, 21)
    scores[0, 10, 8] = 1.0
    scores[0, 10, 11] = 0.6  # Chebyshev distance 3
    assert _kept(nms(scores, radius=4)[0]) == {(10, 8)}
    assert _kept(nms(scores, radius=1)[0]) == {(10, 8), (10, 11)}
    assert nms(scores, radius=4)[0, 10, 8] == 1.0  # kept maxima keep their score


def test_nms_window_is_square_of_radius():
    scores = torch.zeros(1, 21, 21)
    scores[0, 10, 10] = 1.0
    scores[0, 14, 14] = 0.5  # diagonal, Chebyshev 4: inside the 9x9 window
    scores[0, 5, 10] = 0.5  # 5 rows away: outside
    assert _kept(nms(scores, radius=4)[0]) == {(10, 10), (5, 10)}


def test_nms_chain_iterates_until_stable_unlike_two_passes():
    # Decreasing peaks 3 px apart at r=4: each peak's left neighbour is higher, so at first only the
    # head is a local maximum. Each refinement pass frees one more link (suppressed 1, 3, 5 no longer
    # suppress 2, 4, 6). Until-stable keeps every other peak, as greedy NMS does; LightGlue's two passes
    # stop after the third kept peak.
    scores = torch.zeros(1, 9, 30)
    cols = [2, 5, 8, 11, 14, 17, 20, 23]
    for i, c in enumerate(cols):
        scores[0, 4, c] = 1.0 - 0.1 * i
    expected = {(4, c) for c in cols[::2]}
    assert _kept(nms(scores, radius=4)[0]) == expected
    assert expected == _greedy_nms(scores[0], 4)
    assert _kept(nms(scores, radius=4, max_iter=2)[0]) == {(4, 2), (4, 8), (4, 14)}
    assert _kept(nms(scores, radius=4, max_iter=0)[0]) == {(4, 2)}


def test_nms_chain_spaced_beyond_radius_is_untouched():
    # Spaced 5 px at r=4 the peaks never see each other: every one is a local maximum at once.
    scores = torch.zeros(1, 9, 40)
    cols = [2, 7, 12, 17, 22, 27]
    for i, c in enumerate(cols):
        scores[0, 4, c] = 1.0 - 0.1 * i
    assert _kept(nms(scores, radius=4, max_iter=0)[0]) == {(4, c) for c in cols}
    assert _kept(nms(scores, radius=4)[0]) == {(4, c) for c in cols}


def test_nms_matches_greedy_on_random_maps():
    g = torch.Generator().manual_seed(0)
    scores = torch.rand(3, 1, 24, 31, generator=g)
    scores = scores * (torch.rand(3, 1, 24, 31, generator=g) < 0.3)  # sparse, distinct values
    out = nms(scores, radius=2)
    assert out.shape == scores.shape
    for b in range(3):
        assert _kept(out[b, 0]) == _greedy_nms(scores[b, 0], 2)


def test_nms_radius_zero_is_identity():
    scores = torch.rand(2, 1, 8, 9)
    out = nms(scores, radius=0)
    assert torch.equal(out, scores)
    assert out.data_ptr() != scores.data_ptr()


def test_nms_batch_items_are_independent():
    a = torch.zeros(1, 11, 11)
    a[0, 5, 5] = 1.0
    b = torch.zeros(1, 11, 11)
    b[0, 5, 7] = 0.5
    out = nms(torch.cat([a, b]), radius=4)
    assert _kept(out[0]) == {(5, 5)} and _kept(out[1]) == {(5, 7)}


# --- top_k --------------------------------------------------------------------------------------


def test_top_k_order_positions_and_padding():
    scores = torch.zeros(2, 6, 8)
    scores[0, 2, 5] = 0.9  # (x, y) = (5.5, 2.5)
    scores[0, 4, 1] = 0.7
    scores[0, 0, 7] = 0.3
    scores[1, 5, 0] = 0.2
    kps, sc, mask = top_k(scores, k=4)
    assert kps.shape == (2, 4, 2) and sc.shape == (2, 4) and mask.shape == (2, 4)
    assert torch.equal(kps[0, :3], torch.tensor([[5.5, 2.5], [1.5, 4.5], [7.5, 0.5]]))
    assert torch.allclose(sc[0], torch.tensor([0.9, 0.7, 0.3, 0.0]))
    assert mask.tolist() == [[True, True, True, False], [True, False, False, False]]
    assert torch.equal(kps[1, 0], torch.tensor([0.5, 5.5]))
    assert (kps[~mask] == 0).all() and (sc[~mask] == 0).all()


def test_top_k_threshold_and_k_larger_than_image():
    scores = torch.tensor([[[0.1, 0.5], [0.2, 0.0]]])
    kps, sc, mask = top_k(scores, k=6, threshold=0.15)
    assert mask.tolist() == [[True, True, False, False, False, False]]
    assert torch.allclose(sc[0, :2], torch.tensor([0.5, 0.2]))
    assert torch.equal(kps[0, :2], torch.tensor([[1.5, 0.5], [0.5, 1.5]]))


def test_top_k_ties_by_linear_index():
    scores = torch.zeros(1, 5, 5)
    tied = [(4, 0), (0, 3), (2, 2), (0, 1), (3, 4)]  # inserted out of order
    for r, c in tied:
        scores[0, r, c] = 0.5
    scores[0, 1, 1] = 0.8
    kps, sc, mask = top_k(scores, k=4)
    # 0.8 first, then the ties in row-major order: (0,1), (0,3), (2,2); (3,4) and (4,0) are cut.
    assert torch.equal(kps[0], torch.tensor([[1.5, 1.5], [1.5, 0.5], [3.5, 0.5], [2.5, 2.5]]))
    assert mask.all()
    again = top_k(scores.clone(), k=4)
    assert torch.equal(again.keypoints, kps)


def test_top_k_accepts_channel_dim():
    scores = torch.zeros(1, 1, 4, 4)
    scores[0, 0, 3, 2] = 1.0
    kps, _, mask = top_k(scores, k=1)
    assert torch.equal(kps, torch.tensor([[[2.5, 3.5]]])) and mask.all()


# --- dilate_mask / detect -----------------------------------------------------------------------


def test_dilate_mask_is_3x3_square():
    mask = torch.zeros(1, 7, 7, dtype=torch.bool)
    mask[0, 3, 3] = True
    mask[0, 0, 6] = True
    out = dilate_mask(mask, 3)
    expected = torch.zeros(7, 7, dtype=torch.bool)
    expected[2:5, 2:5] = True
    expected[0:2, 5:7] = True
    assert out.dtype == torch.bool and torch.equal(out[0], expected)


def test_detect_with_event_mask_keeps_points_within_one_pixel():
    g = torch.Generator().manual_seed(1)
    scores = torch.rand(2, 1, 40, 48, generator=g) + 0.01
    events = torch.rand(2, 40, 48, generator=g) < 0.02
    dets = detect(scores, k=200, border=4, nms_radius=2, mask=events)
    unmasked = detect(scores, k=200, border=4, nms_radius=2)
    near = F.max_pool2d(events[:, None].float(), 3, stride=1, padding=1)[:, 0] > 0
    for b in range(2):
        pts = dets.keypoints[b][dets.mask[b]].floor().long()
        assert len(pts) > 0
        assert near[b, pts[:, 1], pts[:, 0]].all()
        assert (pts >= 4).all() and (pts[:, 0] < 44).all() and (pts[:, 1] < 36).all()
        free = unmasked.keypoints[b][unmasked.mask[b]].floor().long()
        assert not near[b, free[:, 1], free[:, 0]].all(), "the mask must actually change the result"


def test_detect_mask_is_dilated_by_one_pixel():
    scores = torch.zeros(1, 1, 20, 20)
    scores[0, 0, 10, 11] = 0.9  # 1 px right of the event: kept thanks to the 3x3 dilation
    scores[0, 0, 8, 10] = 0.8  # 2 px above the event: dropped
    scores[0, 0, 14, 5] = 1.0  # no event nearby: dropped
    events = torch.zeros(1, 1, 20, 20, dtype=torch.bool)
    events[0, 0, 10, 10] = True
    dets = detect(scores, k=3, border=2, nms_radius=1, mask=events)
    assert dets.mask.tolist() == [[True, False, False]]
    assert torch.equal(dets.keypoints[0, 0], torch.tensor([11.5, 10.5]))


def test_detect_pipeline_order():
    scores = torch.zeros(1, 20, 20)
    scores[0, 1, 10] = 1.0  # in the border: removed before NMS, so it cannot suppress (4, 10)
    scores[0, 4, 10] = 0.5
    scores[0, 12, 12] = 0.8
    scores[0, 13, 13] = 0.4  # suppressed by (12, 12)
    dets = detect(scores, k=5, border=4, nms_radius=4)
    assert dets.mask.tolist() == [[True, True, False, False, False]]
    assert torch.equal(dets.keypoints[0, :2], torch.tensor([[12.5, 12.5], [10.5, 4.5]]))


# --- sample_descriptors -------------------------------------------------------------------------


def test_sample_descriptors_stride8_cell_centres_exact():
    g = torch.Generator().manual_seed(2)
    desc = torch.randn(2, 16, 5, 7, generator=g)
    cells = torch.tensor([[0, 0], [6, 4], [3, 2], [1, 3]])  # (cx, cy)
    kps = (8 * cells + 4).float()[None].expand(2, -1, -1)
    out = sample_descriptors(desc, kps, stride=8)
    assert out.shape == (2, 4, 16)
    for b in range(2):
        expected = F.normalize(desc[b, :, cells[:, 1], cells[:, 0]].T, dim=-1)
        assert torch.allclose(out[b], expected, atol=1e-6)


def test_sample_descriptors_stride8_bilinear_between_cells():
    g = torch.Generator().manual_seed(3)
    desc = torch.randn(1, 8, 4, 6, generator=g)
    d = desc[0]
    kps = torch.tensor([[[24.0, 12.0], [22.0, 12.0], [20.0, 16.0]]])
    out = sample_descriptors(desc, kps, stride=8)[0]
    half_x = 0.5 * d[:, 1, 2] + 0.5 * d[:, 1, 3]  # x=24 -> u=3.0, between centres 2.5 and 3.5
    quarter_x = 0.75 * d[:, 1, 2] + 0.25 * d[:, 1, 3]  # x=22 -> u=2.75
    half_y = 0.5 * d[:, 1, 2] + 0.5 * d[:, 2, 2]  # (20, 16) -> (u, v) = (2.5, 2.0)
    expected = F.normalize(torch.stack([half_x, quarter_x, half_y]), dim=-1)
    assert torch.allclose(out, expected, atol=1e-6)


def test_sample_descriptors_stride1_reads_pixel():
    g = torch.Generator().manual_seed(4)
    desc = torch.randn(1, 6, 9, 11, generator=g)
    pix = torch.tensor([[0, 0], [10, 8], [3, 7], [5, 2]])  # (col, row)
    kps = pix.float() + torch.tensor([[0.5, 0.5], [0.5, 0.5], [0.99, 0.0], [0.2, 0.7]])
    out = sample_descriptors(desc, kps[None], stride=1)[0]
    expected = F.normalize(desc[0, :, pix[:, 1], pix[:, 0]].T, dim=-1)
    assert torch.allclose(out, expected, atol=1e-6)


@pytest.mark.parametrize("stride", [1, 8])
def test_sample_descriptors_unit_norm(stride):
    g = torch.Generator().manual_seed(5)
    desc = 10 * torch.randn(2, 32, 6, 6, generator=g)
    extent = 6 * stride
    kps = torch.rand(2, 50, 2, generator=g) * extent
    out = sample_descriptors(desc, kps, stride=stride)
    assert out.shape == (2, 50, 32)
    assert torch.allclose(out.norm(dim=-1), torch.ones(2, 50), atol=1e-5)
