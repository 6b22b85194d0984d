"""Event representations: hand-computed splats, edge cases, and agreement with a plain reference."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from einexus import events as ev
from einexus.errors import EinexusError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.reference_voxel import reference_voxel_grid  # noqa: E402

H, W = 6, 8


def _ev(xs, ys, ts, ps):
    """Events in the dtypes the module documents."""
    return (
        np.asarray(xs, dtype=np.float32),
        np.asarray(ys, dtype=np.float32),
        np.asarray(ts, dtype=np.float64),
        np.asarray(ps, dtype=np.int8),
    )


def _random_events(n, height, width, seed=0, margin=2.0, sort=True):
    """Seeded events, coordinates running ``margin`` pixels past every edge to exercise dropping."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-margin, width - 1 + margin, n).astype(np.float32)
    y = rng.uniform(-margin, height - 1 + margin, n).astype(np.float32)
    t = 100.0 + rng.uniform(0.0, 0.05, n)
    if sort:
        t.sort()
    p = rng.choice(np.array([-1, 1], dtype=np.int8), n)
    return x, y, t, p


# --------------------------------------------------------------------------- voxel grid: hand cases


@pytest.mark.parametrize("pol", [1, -1])
def test_single_event_on_integer_pixel_puts_all_weight_in_one_cell(pol):
    grid = ev.voxel_grid(*_ev([2.0], [1.0], [5.0], [pol]), 3, H, W, normalize=False)
    expected = np.zeros((3, H, W), np.float32)
    expected[0, 1, 2] = pol  # t0 == t1: all time weight on bin 0
    np.testing.assert_array_equal(grid, expected)


def test_event_at_bin_centre_goes_to_that_bin_only():
    grid = ev.voxel_grid(*_ev([3.0], [4.0], [0.5], [1]), 3, H, W, normalize=False, t_range=(0.0, 1.0))
    assert np.count_nonzero(grid) == 1
    assert grid[1, 4, 3] == 1.0


def test_fractional_position_splits_bilinearly():
    grid = ev.voxel_grid(*_ev([1.5], [2.25], [0.0], [1]), 1, H, W, normalize=False)
    expected = np.zeros((1, H, W), np.float32)
    expected[0, 2, 1] = 0.5 * 0.75
    expected[0, 2, 2] = 0.5 * 0.75
    expected[0, 3, 1] = 0.5 * 0.25
    expected[0, 3, 2] = 0.5 * 0.25
    np.testing.assert_allclose(grid, expected, atol=1e-7)


def test_time_interpolates_linearly_between_neighbouring_bins():
    # tn = 0.3 * (5 - 1) = 1.2 -> 0.8 to bin 1, 0.2 to bin 2
    grid = ev.voxel_grid(*_ev([4.0], [3.0], [0.3], [-1]), 5, H, W, normalize=False, t_range=(0.0, 1.0))
    assert grid[1, 3, 4] == pytest.approx(-0.8, abs=1e-6)
    assert grid[2, 3, 4] == pytest.approx(-0.2, abs=1e-6)
    assert np.count_nonzero(grid) == 2


def test_first_and_last_event_land_exactly_on_end_bins():
    grid = ev.voxel_grid(*_ev([1.0, 2.0], [1.0, 1.0], [10.0, 10.7], [1, 1]), 4, H, W, normalize=False)
    assert grid[0, 1, 1] == 1.0 and grid[3, 1, 2] == 1.0
    assert np.count_nonzero(grid) == 2  # no stray 1e-16 weights in bins 1 or 2


def test_contributions_off_the_grid_are_dropped():
    # x = -0.5: half on column 0, half off the sensor; y = H - 1 + 0.5: half on the last row.
    grid = ev.voxel_grid(*_ev([-0.5, 3.0], [2.0, H - 0.5], [0.0, 0.0], [1, 1]), 1, H, W, normalize=False)
    assert grid[0, 2, 0] == pytest.approx(0.5)
    assert grid[0, H - 1, 3] == pytest.approx(0.5)
    assert grid.sum() == pytest.approx(1.0)
    far = ev.voxel_grid(*_ev([-5.0, 100.0], [1.0, 1.0], [0.0, 1.0], [1, 1]), 2, H, W, normalize=False)
    assert not far.any()


@pytest.mark.parametrize("num_bins", [1, 2, 5, 16])
def test_unnormalised_sum_equals_polarity_sum_for_in_bounds_events(num_bins):
    rng = np.random.default_rng(num_bins)
    n = 5000
    x = rng.uniform(0, W - 1, n).astype(np.float32)
    y = rng.uniform(0, H - 1, n).astype(np.float32)
    t = np.sort(rng.uniform(0, 1, n))
    p = rng.choice(np.array([-1, 1], np.int8), n)
    grid = ev.voxel_grid(x, y, t, p, num_bins, H, W, normalize=False)
    assert grid.shape == (num_bins, H, W) and grid.dtype == np.float32
    assert float(grid.sum(dtype=np.float64)) == pytest.approx(float(p.sum()), abs=1e-2)
    assert float(np.abs(grid).sum()) <= n + 1e-2
    if num_bins == 1:
        np.testing.assert_allclose(grid, ev.voxel_grid(x, y, t * 0, p, 1, H, W, normalize=False))


def test_normalised_grid_has_zero_mean_unit_std_over_nonzero_cells():
    x, y, t, p = _random_events(3000, 30, 40, seed=3)
    raw = ev.voxel_grid(x, y, t, p, 5, 30, 40, normalize=False)
    grid = ev.voxel_grid(x, y, t, p, 5, 30, 40)
    nonzero = raw != 0
    assert np.array_equal(grid != 0, nonzero)
    vals = grid[nonzero].astype(np.float64)
    assert abs(vals.mean()) < 1e-5
    assert vals.std(ddof=1) == pytest.approx(1.0, abs=1e-5)
    assert abs(raw[nonzero].std() - 1.0) > 0.05  # the normalisation did something


def test_normalise_with_zero_std_only_subtracts_mean():
    # two +1 events on integer pixels: nonzero values [1, 1], std 0 -> both become 0, finite
    grid = ev.voxel_grid(*_ev([1.0, 3.0], [1.0, 1.0], [0.0, 0.0], [1, 1]), 2, H, W)
    assert np.isfinite(grid).all() and not grid.any()
    assert not np.signbit(grid).any()  # no -0.0 left behind in empty cells


# --------------------------------------------------------------------------- voxel grid vs reference


@pytest.mark.parametrize("num_bins", [1, 2, 5, 16])
@pytest.mark.parametrize("normalize", [False, True])
def test_voxel_grid_matches_reference_on_random_events(num_bins, normalize):
    x, y, t, p = _random_events(10_000, 30, 40, seed=num_bins)
    ours = ev.voxel_grid(x, y, t, p, num_bins, 30, 40, normalize=normalize)
    ref = reference_voxel_grid(x, y, t, p, num_bins, 30, 40, normalize=normalize)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)


def test_voxel_grid_matches_reference_when_dense():
    # many events per cell: repeated indices accumulate exactly
    n = 150_000
    x, y, t, p = _random_events(n, 10, 12, seed=7, margin=0.7)
    for normalize in (False, True):
        ours = ev.voxel_grid(x, y, t, p, 4, 10, 12, normalize=normalize)
        ref = reference_voxel_grid(x, y, t, p, 4, 10, 12, normalize=normalize, dtype=torch.float64)
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)


def test_voxel_grid_matches_reference_with_t_range_and_events_outside_it():
    x, y, t, p = _random_events(4000, 20, 25, seed=11)
    t_range = (float(t[500]), float(t[3500]))  # events before/after keep only in-grid time weight
    ours = ev.voxel_grid(x, y, t, p, 6, 20, 25, normalize=False, t_range=t_range)
    ref = reference_voxel_grid(x, y, t, p, 6, 20, 25, normalize=False, t_range=t_range)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)


def test_voxel_grid_matches_float64_reference_at_benchmark_scale():
    # the benchmark's case (1M sorted events, 16 bins, 346x260), past every edge, against float64 sums
    x, y, t, p = _random_events(1_000_000, 260, 346, seed=3, margin=1.5)
    for normalize in (False, True):
        ours = ev.voxel_grid(x, y, t, p, 16, 260, 346, normalize=normalize)
        ref = reference_voxel_grid(x, y, t, p, 16, 260, 346, normalize=normalize, dtype=torch.float64)
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)


@pytest.mark.parametrize("late_event", [False, True], ids=["sorted", "one_late_event"])
def test_voxel_grid_skipping_bins_and_out_of_order(late_event):
    # events only near both ends of the window: the bins between are never touched and must come out 0;
    # one event from the start appended at the end makes the sorted pass give up half-way and start again
    x, y, _, p = _random_events(3000, 20, 25, seed=13)
    t = np.sort(np.concatenate([np.linspace(0.0, 0.15, 1500), np.linspace(0.85, 1.0, 1500)]))
    if late_event:
        x, y, t, p = (np.append(a, v).astype(a.dtype) for a, v in ((x, 3.3), (y, 4.6), (t, 0.05), (p, -1)))
    for normalize in (False, True):
        ours = ev.voxel_grid(x, y, t, p, 10, 20, 25, normalize=normalize, t_range=(0.0, 1.0))
        ref = reference_voxel_grid(
            x, y, t, p, 10, 20, 25, normalize=normalize, t_range=(0.0, 1.0), dtype=torch.float64
        )
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)
    assert not ours[3:7].any()


def test_unsorted_events_give_the_same_grid():
    x, y, t, p = _random_events(5000, 20, 25, seed=5)
    t_range = (float(t[0]), float(t[-1]))
    order = np.random.default_rng(0).permutation(t.size)
    sorted_grid = ev.voxel_grid(x, y, t, p, 5, 20, 25, normalize=False)
    shuffled = ev.voxel_grid(
        x[order], y[order], t[order], p[order], 5, 20, 25, normalize=False, t_range=t_range
    )
    np.testing.assert_allclose(shuffled, sorted_grid, rtol=0, atol=1e-5)


# --------------------------------------------------------------------------- edge cases


ALL_BUILDERS = {
    "voxel": lambda x, y, t, p: ev.voxel_grid(x, y, t, p, 5, H, W),
    "voxel_raw": lambda x, y, t, p: ev.voxel_grid(x, y, t, p, 5, H, W, normalize=False),
    "voxel_1bin": lambda x, y, t, p: ev.voxel_grid(x, y, t, p, 1, H, W),
    "stack": lambda x, y, t, p: ev.event_stack(x, y, t, p, 5, H, W),
    "time_surface": lambda x, y, t, p: ev.time_surface(x, y, t, p, H, W),
    "time_surface_4": lambda x, y, t, p: ev.time_surface(x, y, t, p, H, W, num_bins=4),
    "count": lambda x, y, t, p: ev.event_count_image(x, y, p, H, W),
    "mask": lambda x, y, t, p: ev.event_mask(x, y, H, W, authors_quirk=True),
}


@pytest.mark.parametrize("name", sorted(ALL_BUILDERS))
@pytest.mark.parametrize(
    "events",
    [
        ([], [], [], []),
        ([2.3], [1.7], [3.0], [-1]),
        ([2.0, 2.0, 5.5], [1.0, 1.0, 4.5], [7.0, 7.0, 7.0], [1, -1, 1]),  # t0 == t1
    ],
    ids=["empty", "single", "same_time"],
)
def test_empty_single_and_zero_duration_windows_are_finite(name, events):
    out = ALL_BUILDERS[name](*_ev(*events))
    assert out.shape[-2:] == (H, W)
    assert np.isfinite(out).all()


def test_single_event_normalised_voxel_is_finite_and_zero_mean():
    grid = ev.voxel_grid(*_ev([2.3], [1.7], [3.0], [1]), 3, H, W)
    assert np.isfinite(grid).all()
    assert abs(float(grid[grid != 0].mean())) < 1e-6


def test_zero_duration_window_puts_everything_in_bin_zero():
    x, y, t, p = _random_events(200, H, W, margin=0.0)
    grid = ev.voxel_grid(x, y, np.full_like(t, 3.0), p, 4, H, W, normalize=False)
    assert not grid[1:].any()
    assert float(grid[0].sum()) == pytest.approx(float(p.sum()), abs=1e-4)


def test_nan_coordinates_are_dropped_not_propagated():
    x, y, t, p = _ev([np.nan, 2.0], [1.0, 1.0], [0.0, 1.0], [1, 1])
    grid = ev.voxel_grid(x, y, t, p, 2, H, W, normalize=False)
    assert np.isfinite(grid).all() and grid.sum() == pytest.approx(1.0)


def test_length_mismatch_is_a_one_line_error():
    with pytest.raises(EinexusError, match="differ in length") as info:
        ev.voxel_grid(*_ev([1.0, 2.0], [1.0], [0.0, 1.0], [1, 1]), 2, H, W)
    assert "\n" not in str(info.value)
    with pytest.raises(EinexusError, match="differ in length"):
        ev.event_count_image([1.0], [1.0], [1, 1], H, W)


def test_zero_one_polarity_is_rejected():
    with pytest.raises(EinexusError, match="polarity"):
        ev.voxel_grid(*_ev([1.0, 2.0], [1.0, 1.0], [0.0, 1.0], [0, 1]), 2, H, W)


@pytest.mark.parametrize("bad", [0, -3, 2.5])
def test_bad_sizes_are_rejected(bad):
    with pytest.raises(EinexusError, match="num_bins"):
        ev.voxel_grid(*_ev([1.0], [1.0], [0.0], [1]), bad, H, W)


# --------------------------------------------------------------------------- event stack


def test_event_stack_splits_time_equally_and_rounds_to_nearest_pixel():
    x, y, t, p = _ev(
        [1.4, 1.6, 2.5, 1.5, 3.0, 3.0],
        [0.0, 0.0, 0.0, 2.49, 2.0, 2.0],
        [0.0, 0.49, 0.2, 0.5, 0.75, 1.0],
        [1, 1, -1, -1, 1, 1],
    )
    stack = ev.event_stack(x, y, t, p, 2, H, W)
    expected = np.zeros((2, H, W), np.float32)
    expected[0, 0, 1] = 1  # x=1.4 -> 1
    expected[0, 0, 2] = 1  # x=1.6 -> 2
    expected[0, 0, 3] = -1  # x=2.5 -> 3: half up, not numpy's half-to-even
    expected[1, 2, 2] = -1  # x=1.5 -> 2 (half up), y=2.49 -> 2, t=0.5 opens slice 1
    expected[1, 2, 3] = 2  # t=0.75 and t=t1 both in the last slice
    np.testing.assert_array_equal(stack, expected)


@pytest.mark.parametrize("num_bins", [1, 2, 5, 16])
def test_event_stack_conserves_in_bounds_polarity(num_bins):
    x, y, t, p = _random_events(3000, H, W, seed=num_bins, margin=0.0)
    stack = ev.event_stack(x, y, t, p, num_bins, H, W)
    assert stack.shape == (num_bins, H, W)
    assert float(stack.sum()) == float(p.sum())
    assert np.array_equal(stack, np.round(stack))  # no interpolation


# --------------------------------------------------------------------------- time surface


def test_time_surface_sends_negative_polarity_to_negative_channel():
    x, y, t, p = _ev([1.0, 3.0, 3.0, 5.0], [1.0, 2.0, 2.0, 4.0], [0.0, 0.25, 0.5, 1.0], [-1, 1, -1, 1])
    ts = ev.time_surface(x, y, t, p, H, W)  # tau = 1/3
    assert ts.shape == (2, H, W)
    pos, neg = ts
    assert pos[4, 5] == pytest.approx(1.0)  # fired at the window end
    assert pos[2, 3] == pytest.approx(np.exp(-0.75 * 3))
    assert neg[2, 3] == pytest.approx(np.exp(-0.5 * 3))
    assert neg[1, 1] == pytest.approx(np.exp(-3.0))
    assert pos[1, 1] == 0 and neg[4, 5] == 0
    assert np.count_nonzero(ts) == 4


def test_time_surface_keeps_the_latest_event_even_if_unsorted():
    x, y, t, p = _ev([2.0, 2.0, 2.0, 0.0], [2.0, 2.0, 2.0, 0.0], [0.9, 0.2, 0.5, 1.0], [1, 1, 1, 1])
    ts = ev.time_surface(x, y, t, p, H, W, tau=0.5, t_range=(0.0, 1.0))
    assert ts[0, 2, 2] == pytest.approx(np.exp(-0.1 / 0.5))


def test_time_surface_slices_and_single_channel():
    x, y, t, p = _ev([1.0, 1.0, 2.0], [1.0, 1.0, 2.0], [0.0, 0.5, 1.0], [1, -1, -1])
    ts = ev.time_surface(x, y, t, p, H, W, num_bins=4)  # slices [0, .5) and [.5, 1], tau = 1/6
    assert ts[0, 1, 1] == pytest.approx(np.exp(-3.0))  # pos, slice 0
    assert ts[3, 1, 1] == pytest.approx(1.0 * np.exp(-0.5 * 6))  # neg, slice 1, t=0.5
    assert ts[3, 2, 2] == pytest.approx(1.0)
    assert not ts[1].any() and not ts[2].any()
    one = ev.time_surface(x, y, t, p, H, W, num_bins=1)
    assert one.shape == (1, H, W)
    assert one[0, 1, 1] == pytest.approx(np.exp(-1.5)) and one[0, 2, 2] == pytest.approx(1.0)
    with pytest.raises(EinexusError, match="even"):
        ev.time_surface(x, y, t, p, H, W, num_bins=3)


# --------------------------------------------------------------------------- mask and counts


def test_event_mask_exact_versus_authors_quirk():
    x = np.concatenate([np.full(300, 1.0), [4.2]]).astype(np.float32)
    y = np.concatenate([np.full(300, 2.0), [3.9]]).astype(np.float32)
    exact = ev.event_mask(x, y, H, W)
    quirk = ev.event_mask(x, y, H, W, authors_quirk=True)
    assert exact.dtype == bool and exact.shape == (H, W)
    assert exact[2, 1] and exact[4, 4] and exact.sum() == 2
    assert quirk[2, 1] and not quirk[4, 4]  # 1 / 300 * 255 -> 0 as uint8
    # with the busiest pixel at 255 events the quirk still keeps single-event pixels
    assert np.array_equal(ev.event_mask(x[45:], y[45:], H, W, authors_quirk=True), exact)
    assert not ev.event_mask([], [], H, W, authors_quirk=True).any()


def test_event_count_image_is_normalised_by_busiest_pixel():
    x, y, t, p = _ev([1.0, 1.2, 0.9, 5.0], [1.0, 0.8, 1.1, 5.0], [0, 1, 2, 3], [1, -1, -1, 1])
    img = ev.event_count_image(x, y, p, H, W)
    assert img.shape == (H, W) and img.dtype == np.float32
    assert img[1, 1] == 1.0 and img[5, 5] == pytest.approx(1 / 3) and np.count_nonzero(img) == 2
    assert not ev.event_count_image([], [], [], H, W).any()


# --------------------------------------------------------------------------- dispatcher


def test_represent_dispatches_by_name():
    x, y, t, p = _random_events(500, H, W, seed=2)
    np.testing.assert_array_equal(
        ev.represent("voxel", x, y, t, p, 4, H, W), ev.voxel_grid(x, y, t, p, 4, H, W)
    )
    np.testing.assert_array_equal(
        ev.represent("stack", x, y, t, p, 3, H, W), ev.event_stack(x, y, t, p, 3, H, W)
    )
    np.testing.assert_array_equal(
        ev.represent("time_surface", x, y, t, p, 4, H, W, tau=0.01),
        ev.time_surface(x, y, t, p, H, W, tau=0.01, num_bins=4),
    )
    with pytest.raises(EinexusError, match="unknown event representation 'histogram'") as info:
        ev.represent("histogram", x, y, t, p, 4, H, W)
    assert "\n" not in str(info.value)
