"""Training views for distillation: crops stay inside the frame where they fit rotated, and image, tensor and
mask warp alike."""

from __future__ import annotations

import numpy as np
import pytest

from einexus.errors import EinexusError
from einexus.train.views import (
    ViewParams,
    apply_to_points,
    sample_frame_views,
    sample_view,
    warp_image,
    warp_mask,
    warp_tensor,
)

W, H = 120, 90


def _frame_corners(A: np.ndarray, crop: int) -> np.ndarray:
    corners = np.array([[0, 0], [crop, 0], [0, crop], [crop, crop]], dtype=float)
    return apply_to_points(np.linalg.inv(np.vstack([A, [0, 0, 1]]))[:2], corners)


def _assert_inside_frame(A: np.ndarray, crop: int) -> None:
    frame_corners = _frame_corners(A, crop)
    assert (frame_corners >= -1e-9).all()
    assert (frame_corners[:, 0] <= W + 1e-9).all() and (frame_corners[:, 1] <= H + 1e-9).all()


def test_rotated_crop_corners_stay_inside_the_frame() -> None:
    rng = np.random.default_rng(0)
    params = ViewParams(crop=48, rotation_deg=10, flips=True)
    for _ in range(200):
        _assert_inside_frame(sample_view(rng, W, H, params), 48)


def test_views_are_seeded_and_use_rotations_and_flips() -> None:
    params = ViewParams(crop=32, rotation_deg=10, flips=True)
    a = [sample_view(np.random.default_rng(1), W, H, params) for _ in range(2)]
    assert np.array_equal(a[0], a[1])
    views = [sample_view(np.random.default_rng(k), W, H, params) for k in range(64)]
    dets = np.array([np.linalg.det(v[:, :2]) for v in views])
    assert np.allclose(np.abs(dets), 1.0)
    assert (dets < 0).any() and (dets > 0).any()  # one flip mirrors, two flips rotate by 180 deg
    angles = [np.degrees(np.arctan2(v[1, 0], v[0, 0])) for v in views if np.linalg.det(v[:, :2]) > 0]
    assert max(abs(((a + 90) % 180) - 90) for a in angles) <= 10 + 1e-9


def test_a_crop_too_wide_to_rotate_is_centred_and_its_padding_has_no_events() -> None:
    # 88 px rotated by up to 10 deg needs up to 102 px: too many for 90 rows, not for 120 columns
    rng = np.random.default_rng(0)
    params = ViewParams(crop=88, rotation_deg=10, flips=True)
    centred = []
    for _ in range(50):
        A = sample_view(rng, W, H, params)
        corners = _frame_corners(A, 88)
        assert (corners[:, 0] >= -1e-9).all() and (corners[:, 0] <= W + 1e-9).all()
        if np.ptp(corners[:, 1]) > H:  # this angle does not fit the rows: centred on them, padded
            assert np.isclose(corners[:, 1].mean(), H / 2)
            if np.ptp(corners[:, 1]) > H + 2:  # whole padding pixels, which have no events
                assert warp_mask(np.ones((H, W), bool), A, 88).sum() < 88 * 88
            centred.append(corners[:, 0].mean())
        else:
            _assert_inside_frame(A, 88)
    assert len(centred) > 10 and np.ptp(centred) > 1.0  # still random along the columns


def test_a_crop_larger_than_the_frame_is_refused() -> None:
    with pytest.raises(EinexusError, match="a 91px crop does not fit a 120x90 frame"):
        sample_view(np.random.default_rng(0), W, H, ViewParams(crop=91, rotation_deg=0, flips=False))
    with pytest.raises(EinexusError, match="does not fit"):
        sample_frame_views(np.random.default_rng(0), W, H, ViewParams(91, 10, False), 2, 8)


def _centroid(values: np.ndarray) -> np.ndarray:
    rows, cols = np.mgrid[0 : values.shape[0], 0 : values.shape[1]]
    return np.array([(values * (cols + 0.5)).sum(), (values * (rows + 0.5)).sum()]) / values.sum()


def test_image_tensor_and_mask_see_the_same_pixel() -> None:
    # one bright frame pixel must land where apply_to_points sends its centre, in all three warps
    rng = np.random.default_rng(5)
    params = ViewParams(crop=40, rotation_deg=0, flips=True)
    for _ in range(20):
        A = sample_view(rng, W, H, params)
        inverse = np.linalg.inv(np.vstack([A, [0, 0, 1]]))[:2]
        c, r = np.floor(apply_to_points(inverse, np.array([[20.0, 20.0]]))[0]).astype(int)
        target = apply_to_points(A, np.array([[c + 0.5, r + 0.5]]))[0]
        image = np.zeros((H, W), np.float32)
        image[r, c] = 1.0  # OpenCV interpolates at 1/32 px, hence the tolerance below
        assert np.allclose(_centroid(warp_image(image, A, 40)), target, atol=1 / 32)
        tensor = warp_tensor(np.stack([image, 2 * image]), A, 40)
        assert np.allclose(tensor[1], 2 * tensor[0])
        assert np.allclose(_centroid(tensor[1]), target, atol=1 / 32)
        warped = warp_mask(image > 0, A, 40)
        assert warped.sum() == 1
        assert np.abs(_centroid(warped.astype(float)) - target).max() <= 0.5 + 1e-9


def test_rotated_mask_never_invents_event_pixels() -> None:
    rng = np.random.default_rng(2)
    mask = rng.random((H, W)) < 0.05
    A = sample_view(rng, W, H, ViewParams(crop=48, rotation_deg=10, flips=True))
    warped = warp_mask(mask, A, 48)
    assert warped.dtype == bool
    assert warped.sum() <= mask.sum()


@pytest.mark.parametrize("stride", [1, 8])
def test_frame_view_crops_are_the_canvas_pixels_inside_the_frame(stride: int) -> None:
    # each crop is the rotated frame's canvas at a whole-pixel (stride-aligned) offset, with no padding
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (H, W)).astype(np.uint8)
    params = ViewParams(crop=32, rotation_deg=10, flips=True)
    for _ in range(20):
        canvas, size, views, offsets = sample_frame_views(rng, W, H, params, 5, stride)
        assert views.shape == (5, 2, 3) and (offsets % stride == 0).all()
        assert size[0] % stride == 0 and size[1] % stride == 0
        warped = warp_image(image, canvas, size)
        assert warped.shape == (size[1], size[0])
        for A, (x, y) in zip(views, offsets, strict=True):
            # the same sampling points; OpenCV rounds them to 1/32 px and the result to an integer, so white
            # noise may differ by 255 / 32 + 1 grey levels
            diff = warped[y : y + 32, x : x + 32].astype(int) - warp_image(image, A, 32).astype(int)
            assert np.abs(diff).max() <= 255 / 32 + 1 and np.abs(diff).mean() < 0.2
            _assert_inside_frame(A, 32)


def test_frame_views_are_seeded() -> None:
    params = ViewParams(crop=32, rotation_deg=10, flips=True)
    a, b = (sample_frame_views(np.random.default_rng(4), W, H, params, 3, 1) for _ in range(2))
    assert np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])


@pytest.mark.parametrize("stride", [1, 8])
def test_the_paper_crop_on_mvsec_frames_is_cut_inside_the_canvas(stride: int) -> None:
    # 256 px rotated by up to 10 deg on 346x260: centred on the rows, and still whole on the canvas
    rng = np.random.default_rng(6)
    for _ in range(20):
        canvas, size, views, offsets = sample_frame_views(rng, 346, 260, ViewParams(256, 10, True), 4, stride)
        assert (offsets >= 0).all() and (offsets + 256 <= np.array(size)).all()
        rows = np.array([_frame_corners(A, 256)[:, 1].mean() for A in views])
        assert np.abs(rows - 130).max() <= stride
