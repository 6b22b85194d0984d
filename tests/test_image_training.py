"""Self-supervised image-extractor training: homographies, the SiLK-style losses, a tiny training that
learns, bit-identical resumption, and the extractors step end to end on a tiny config."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from einexus.data.homographies import (
    HomographyRanges,
    PhotometricNoise,
    centred_views,
    photometric_noise,
    place_views,
    sample_homography,
    sample_view_pair,
    warp_view,
)
from einexus.train import image_extractor as ie

RANGES = HomographyRanges(max_rotation_deg=30.0, scale=(0.8, 1.25), max_perspective=0.1, max_translation=0.1)
NONE = HomographyRanges(max_rotation_deg=0.0, scale=(1.0, 1.0), max_perspective=0.0, max_translation=0.0)

TINY = {
    "superpoint": {"steps": 6, "batch": 2, "crop": 32, "lr": 1.0e-3},
    "silk": {"steps": 6, "batch": 2, "crop": 16, "lr": 1.0e-3},
    "weight_decay": 1.0e-4,
    "warmup_steps": 2,
    "temperature": 0.05,
    "keypoint_weight": 1.0,
    "match_tolerance_px": 1.0,
    "frame_probability": 0.5,
    "checkpoint_every": 2,
    "log_every": 1,
    "homography": {
        "max_rotation_deg": 20.0,
        "scale": [0.9, 1.1],
        "max_perspective": 0.05,
        "max_translation": 0.05,
    },
    "photometric": {"brightness": 0.05, "contrast": 0.1, "noise_std": 0.01},
}


@pytest.fixture(autouse=True)
def one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def texture(seed: int, size: tuple[int, int] = (96, 128)) -> np.ndarray:
    """A smooth random uint8 texture (blurred noise), so that bilinear warps are accurate."""
    rng = np.random.default_rng(seed)
    noise = torch.from_numpy(rng.uniform(0, 1, size=(1, 1, *size)).astype(np.float32))
    smooth = F.avg_pool2d(
        F.avg_pool2d(noise, 5, 1, 2, count_include_pad=False), 5, 1, 2, count_include_pad=False
    )
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    return (smooth[0, 0].numpy() * 255).round().astype(np.uint8)


def apply(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    h = np.c_[points, np.ones(len(points))] @ H.T
    return h[:, :2] / h[:, 2:]


# --- homographies -------------------------------------------------------------------------------------------


def test_sample_homography_is_seeded_and_within_ranges():
    a = [sample_homography(np.random.default_rng(7), 64, 96, RANGES) for _ in range(2)]
    assert np.array_equal(a[0], a[1])
    assert not np.array_equal(a[0], sample_homography(np.random.default_rng(8), 64, 96, RANGES))
    rng = np.random.default_rng(0)
    centre = np.array([[48.0, 32.0]])
    for _ in range(200):
        H = sample_homography(rng, 64, 96, RANGES)
        shift = apply(H, centre)[0] - centre[0]
        assert abs(shift[0]) <= 0.1 * 96 + 1e-9 and abs(shift[1]) <= 0.1 * 64 + 1e-9
        # at the centre the perspective term has no first-order effect: the Jacobian is scale * rotation
        eps = 1e-4
        J = (apply(H, centre + [[eps, 0.0], [0.0, eps]]) - apply(H, centre)) / eps
        scale = math.sqrt(abs(np.linalg.det(J)))
        assert 0.8 - 1e-3 <= scale <= 1.25 + 1e-3
        angle = math.degrees(math.atan2(J[1, 0], J[0, 0]))
        assert abs(angle) <= 30.0 + 0.1
    assert np.allclose(sample_homography(rng, 64, 96, NONE), np.eye(3))


def test_place_views_keeps_both_footprints_inside_the_image():
    rng = np.random.default_rng(1)
    corners = np.array([[0.0, 0.0], [48.0, 0.0], [0.0, 40.0], [48.0, 40.0]])
    for _ in range(100):
        H = sample_homography(rng, 40, 48, RANGES)
        T0 = place_views(H, 40, 48, (120, 100), rng)
        assert T0 is not None
        for T in (T0, T0 @ np.linalg.inv(H)):
            p = apply(T, corners)
            assert (p >= -1e-9).all() and (p[:, 0] <= 100 + 1e-9).all() and (p[:, 1] <= 120 + 1e-9).all()
    angle = math.radians(20.0)
    rotation = np.array(
        [[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0], [0, 0, 1]]
    )
    about_centre = (
        np.array([[1.0, 0, 24], [0, 1, 20], [0, 0, 1]])
        @ rotation
        @ np.array([[1.0, 0, -24], [0, 1, -20], [0, 0, 1]])
    )
    assert place_views(about_centre, 40, 48, (44, 52), rng) is None  # the rotated view cannot fit
    T = centred_views(np.eye(3), 40, 48, (60, 80))
    assert np.allclose(apply(T, np.array([[24.0, 20.0]])), [[40.0, 30.0]])


def test_view_pair_content_agrees_through_H():
    image = texture(3, (160, 200))
    pair = sample_view_pair(image, 48, 64, RANGES, np.random.default_rng(5))
    assert pair.view0.shape == pair.view1.shape == (48, 64) and pair.view0.dtype == np.float32
    yy, xx = np.mgrid[8:40, 8:56]
    p0 = np.c_[xx.ravel(), yy.ravel()] + 0.5
    p1 = apply(pair.H, p0)
    inside = (p1[:, 0] > 1) & (p1[:, 0] < 63) & (p1[:, 1] > 1) & (p1[:, 1] < 47)
    assert np.allclose(warp_view(pair.view1, np.eye(3), 48, 64), pair.view1, atol=1e-6)  # identity warp
    cols, rows = p1[inside, 0] - 0.5, p1[inside, 1] - 0.5
    c0, r0 = np.floor(cols).astype(int), np.floor(rows).astype(int)
    fc, fr = cols - c0, rows - r0
    v = pair.view1
    sampled = (
        v[r0, c0] * (1 - fc) * (1 - fr)
        + v[r0, c0 + 1] * fc * (1 - fr)
        + v[r0 + 1, c0] * (1 - fc) * fr
        + v[r0 + 1, c0 + 1] * fc * fr
    )
    ref = pair.view0[yy.ravel()[inside], xx.ravel()[inside]]
    error = np.abs(sampled - ref).mean()
    shuffled = np.abs(np.random.default_rng(0).permutation(sampled) - ref).mean()
    assert inside.mean() > 0.5
    assert error < 0.02 < shuffled / 3


def test_photometric_noise_is_seeded_and_bounded():
    view = texture(1, (32, 32)).astype(np.float32) / 255
    noise = PhotometricNoise(brightness=0.2, contrast=0.3, noise_std=0.05)
    a = photometric_noise(view, np.random.default_rng(2), noise)
    b = photometric_noise(view, np.random.default_rng(2), noise)
    assert np.array_equal(a, b) and a.dtype == np.float32
    assert a.min() >= 0 and a.max() <= 1 and not np.allclose(a, view)
    assert np.allclose(
        photometric_noise(view, np.random.default_rng(2), PhotometricNoise(0, 0, 0)), view, atol=1e-6
    )


# --- losses on crafted cases --------------------------------------------------------------------------------


def translation(dx: float, dy: float) -> torch.Tensor:
    return torch.tensor([[[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]]], dtype=torch.float64)


def test_nearest_location_of_a_one_cell_shift():
    centres = ie.location_centres(16, 24, 8, torch.device("cpu"))  # 2 x 3 cells
    assert centres[:3].tolist() == [[4.0, 4.0], [12.0, 4.0], [20.0, 4.0]]
    moved = ie.warp_points(centres, translation(8.0, 0.0))
    assert ie.nearest_location(moved, 16, 24, 8).tolist() == [[1, 2, -1, 4, 5, -1]]


def unit(shape: tuple[int, ...], seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return F.normalize(torch.randn(shape, generator=g), dim=1)


@pytest.mark.parametrize("stride", [1, 8])
def test_descriptor_loss_rewards_correct_correspondences(stride):
    desc = unit((1, 16, 4, 4), 0)
    eye = torch.eye(3, dtype=torch.float64)[None]
    same = ie.descriptor_loss(desc, desc, eye, stride, temperature=0.05)
    other = ie.descriptor_loss(desc, unit((1, 16, 4, 4), 1), eye, stride, temperature=0.05)
    assert same < 0.05 and other > 2.0
    # view 1 = view 0 moved right by one location: low only if the descriptors moved along
    shift = translation(float(stride), 0.0)
    moved = torch.roll(desc, shifts=1, dims=3)
    assert ie.descriptor_loss(desc, moved, shift, stride, 0.05) < 0.05
    assert ie.descriptor_loss(desc, desc, shift, stride, 0.05) > 1.0


def test_descriptor_loss_without_overlap_is_zero():
    desc = unit((1, 8, 4, 4), 0).requires_grad_()
    loss = ie.descriptor_loss(desc, desc, translation(100.0, 0.0), 1, 0.1)
    loss.backward()
    assert loss == 0 and torch.isfinite(desc.grad).all()


def test_silk_matchability_identity_versus_unrelated():
    desc = unit((1, 32, 16, 16), 4)
    eye = torch.eye(3, dtype=torch.float64)[None]
    pos0, pos1 = ie.silk_matchable(desc, desc, eye, tolerance=1.0)
    assert pos0.all() and pos1.all()
    pos0, _ = ie.silk_matchable(desc, unit((1, 32, 16, 16), 5), eye, tolerance=1.0)
    assert pos0.float().mean() < 0.2
    # view 1 = view 0 moved right by 1 px (descriptors moved along): every pixel with a partner matches
    pos0, pos1 = ie.silk_matchable(desc, torch.roll(desc, 1, dims=3), translation(1.0, 0.0), 1.0)
    valid = ie.valid_pixels(translation(1.0, 0.0), 16, 16)
    assert not valid.reshape(16, 16)[:, -1].any() and torch.equal(pos0, valid)
    assert not pos1.reshape(16, 16)[:, 0].any() and pos1.sum() == pos0.sum()


def test_silk_matchability_refuses_tied_descriptors():
    flat = F.normalize(torch.ones(1, 8, 6, 6), dim=1)  # a featureless region: every pixel looks the same
    pos0, pos1 = ie.silk_matchable(flat, flat, torch.eye(3, dtype=torch.float64)[None], 1.0)
    assert not pos0.any() and not pos1.any()


def test_cell_matchable_identity_versus_unrelated():
    desc = unit((2, 32, 4, 4), 6)
    eye = torch.eye(3, dtype=torch.float64)[None].repeat(2, 1, 1)
    assert ie.cell_matchable(desc, desc, eye, 8).all()
    assert ie.cell_matchable(desc, unit((2, 32, 4, 4), 7), eye, 8).float().mean() < 0.3
    shifted = ie.cell_matchable(desc, desc, translation(8.0, 0.0).repeat(2, 1, 1), 8)
    assert not shifted.reshape(2, 4, 4)[..., -1].any()  # no partner inside view 1


def test_localisation_margin_prefers_corners_to_edges_and_flat_areas():
    image = np.zeros((40, 40), np.float32)
    image[20:, 20:] = 1.0  # one corner at (20, 20), edges along row 20 and column 20
    rng = np.random.default_rng(0)
    view = torch.from_numpy(image + rng.normal(0, 0.01, image.shape).astype(np.float32))[None, None]
    other = torch.from_numpy(image + rng.normal(0, 0.01, image.shape).astype(np.float32))[None, None]
    eye = torch.eye(3, dtype=torch.float64)[None]
    loc = (ie.localisation_margin(view, other, eye, 1.0) > 0).reshape(40, 40)
    assert loc[18:22, 18:22].any()  # at the corner
    assert not loc[20, 30:36].any() and not loc[30:36, 20].any()  # edges: shifts along them tie
    assert loc[5:15, 5:15].float().mean() < 0.3  # flat, noise only: a random shift wins most of the time


def test_superpoint_matchable_needs_both_criteria():
    image = torch.from_numpy(texture(2, (32, 32)).astype(np.float32) / 255)[None, None]
    desc = unit((1, 32, 4, 4), 8)
    eye = torch.eye(3, dtype=torch.float64)[None]
    margin0, margin1 = ie.superpoint_matchable(image, image, desc, desc, eye, 8, 1.0)
    loc = ie.localisation_margin(image, image, eye, 1.0) > 0
    assert torch.equal(margin0 > 0, loc) and torch.equal(margin1 > 0, loc) and loc.any()
    assert torch.equal(margin0[loc], ie.localisation_margin(image, image, eye, 1.0)[loc])
    unrelated = ie.superpoint_matchable(image, image, desc, unit((1, 32, 4, 4), 9), eye, 8, 1.0)[0]
    assert (unrelated > 0).sum() < loc.sum()


def test_cell_targets_and_superpoint_keypoint_loss():
    margin = torch.full((1, 8, 16), -0.3)
    margin[0, 2, 3], margin[0, 5, 6] = 0.2, 0.5  # two matchable pixels in cell 0; the second is better
    margin[0, 1, 1] = float("-inf")  # not matchable at all (no correspondence or cell not matchable)
    valid = torch.ones_like(margin, dtype=torch.bool)
    valid[0, 0, 15] = False  # cell 1 is not fully inside the other view
    target, cell_valid = ie.cell_targets(margin.reshape(1, -1), valid.reshape(1, -1), 8, 16, 8)
    assert target.shape == (1, 65, 1, 2) and cell_valid.tolist() == [[[True, False]]]
    assert target[0, 5 * 8 + 6, 0, 0] == 1 and target[0, :, 0, 0].sum() == 1
    assert target[0, 64, 0, 1] == 1 and target[0, :64, 0, 1].sum() == 0  # no positive margin: dustbin
    right = torch.log(target.clamp(min=1e-6))
    wrong = torch.zeros_like(target)
    wrong[:, 10] = 10.0
    assert ie.superpoint_keypoint_loss(right, target, cell_valid) < 1e-3
    assert ie.superpoint_keypoint_loss(wrong, target, cell_valid) > 5


def test_cell_targets_take_peaks_not_cell_borders():
    """A margin rising across cell 0 into cell 1 peaks inside cell 1: cell 0 gets the dustbin, not its
    border pixel, and cell 1 its peak."""
    columns = torch.arange(16, dtype=torch.float32)
    margin = (1.0 - (columns - 11).abs() / 16).expand(8, 16).clone()  # peak at column 11 (cell 1)
    margin[:, 11] += torch.arange(8) / 100  # a unique peak: row 7
    target, _ = ie.cell_targets(margin.reshape(1, -1), torch.ones(1, 128, dtype=torch.bool), 8, 16, 8)
    assert target[0, 64, 0, 0] == 1
    assert target[0, 7 * 8 + 3, 0, 1] == 1


def test_silk_keypoint_loss_ignores_invalid_pixels():
    positive = torch.tensor([[True, False, True]])
    valid = torch.tensor([[True, True, False]])
    logits = torch.tensor([[[[10.0, -10.0, -10.0]]]])
    assert ie.silk_keypoint_loss(logits, positive, valid) < 1e-3
    assert ie.silk_keypoint_loss(-logits, positive, valid) > 5


def test_warmup_cosine_schedule():
    f = ie.warmup_cosine(2, 10)
    assert [f(0), f(1)] == [0.5, 1.0]
    assert f(2) == 1.0 and abs(f(6) - 0.5) < 1e-12 and abs(f(10)) < 1e-12


# --- training -----------------------------------------------------------------------------------------------


def images() -> ie.TrainingImages:
    return ie.TrainingImages(photos=[texture(s) for s in range(3)], frames=[texture(10, (48, 64))])


def test_tiny_training_lowers_the_loss(tmp_path):
    cfg = copy.deepcopy(TINY)
    cfg["superpoint"].update(steps=40, lr=2.0e-3)
    cfg.update(log_every=10, checkpoint_every=40, warmup_steps=4)
    logged = []
    model = ie.train_image_extractor(
        "superpoint", images(), cfg, 0, tmp_path / "ckpt.pt", on_log=lambda s, m: logged.append((s, m))
    )
    assert [s for s, _ in logged] == [10, 20, 30, 40]
    first, last = logged[0][1], logged[-1][1]
    assert last["descriptor_loss"] < 0.8 * first["descriptor_loss"], logged
    assert last["loss"] < first["loss"]
    assert not model.training and model.weights_source.startswith("trained:einexus")
    assert (tmp_path / "ckpt.pt").exists()


class Interrupt(Exception):
    pass


@pytest.mark.parametrize("extractor", ["superpoint", "silk"])
def test_resume_after_interruption_is_bit_identical(tmp_path, extractor):
    full = ie.train_image_extractor(extractor, images(), TINY, 3, tmp_path / "full.pt")

    def stop(step, _):
        if step == 3:  # after the step-2 checkpoint; step 3's work is lost
            raise Interrupt

    with pytest.raises(Interrupt):
        ie.train_image_extractor(extractor, images(), TINY, 3, tmp_path / "cut.pt", on_log=stop)
    resumed_steps = []
    resumed = ie.train_image_extractor(
        extractor, images(), TINY, 3, tmp_path / "cut.pt", on_log=lambda s, _: resumed_steps.append(s)
    )
    assert resumed_steps == [3, 4, 5, 6]
    a, b = full.state_dict(), resumed.state_dict()
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    fresh = ie.initial_model(extractor, 3).state_dict()
    assert not all(torch.equal(a[k], fresh[k]) for k in a)  # it did train


def test_a_checkpoint_of_another_config_is_set_aside_and_training_starts_afresh(tmp_path, caplog):
    ie.train_image_extractor("superpoint", images(), TINY, 0, tmp_path / "ckpt.pt")
    first = (tmp_path / "ckpt.pt").read_bytes()
    steps = []
    changed = ie.train_image_extractor(
        "superpoint", images(), TINY, 1, tmp_path / "ckpt.pt", on_log=lambda s, _: steps.append(s)
    )
    assert steps == [1, 2, 3, 4, 5, 6]  # every step trained again, none resumed
    assert (tmp_path / "ckpt.pt.stale").read_bytes() == first
    fresh = ie.train_image_extractor("superpoint", images(), TINY, 1, tmp_path / "fresh.pt")
    a, b = changed.state_dict(), fresh.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert "key 'seed' is 0 in the checkpoint, 1 in this run" in caplog.text


def test_untrainable_and_bad_crop_are_one_line_errors(tmp_path):
    with pytest.raises(ie.EinexusError, match="no self-supervised training for 'disk'"):
        ie.train_image_extractor("disk", images(), TINY, 0, tmp_path / "c.pt")
    bad = copy.deepcopy(TINY)
    bad["superpoint"]["crop"] = 36
    with pytest.raises(ie.EinexusError, match="multiple of its stride 8"):
        ie.train_image_extractor("superpoint", images(), bad, 0, tmp_path / "c.pt")
