"""The synthetic MVSEC is physically right: event polarity, depth-and-pose correspondences, rectification."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from einexus.data.camera import PinholeCamera
from einexus.data.rectify import rectification_maps, rectify_events
from einexus.data.render import Renderer
from einexus.data.scene import Scene, random_scene
from einexus.data.sequence import Sequence
from einexus.data.simulator import SimulatorParams, simulate_events
from einexus.data.synthetic import CameraSpec, synthetic_calibration
from einexus.data.textures import TextureAtlas
from einexus.data.trajectory import random_flight
from einexus.geometry import grid_pixels, relative_pose, warp_with_depth


@pytest.fixture(scope="module")
def small_world():
    calib = synthetic_calibration(CameraSpec(width=128, height=96))
    scene = random_scene(np.random.default_rng(3), "indoor", 8)
    flight = random_flight(np.random.default_rng(4), scene.safe_lo, scene.safe_hi, 0.6, 30.0)
    rect = PinholeCamera(calib.P[:3, :3], calib.camera.width, calib.camera.height)
    return calib, Renderer(scene, calib.camera, rect, calib.R_rect, flight)


def test_event_polarity_follows_log_intensity_change(small_world):
    """Each event's polarity is the sign of its pixel's log-intensity change over its render step."""
    _, renderer = small_world
    params = SimulatorParams(
        noise_rate_hz=0.0, contrast_pos=0.3, contrast_neg=0.3, step_quantile=0.995, min_step_s=1e-4
    )
    rendered: dict[float, np.ndarray] = {}

    def render(t: float) -> np.ndarray:
        rendered[t] = np.log(renderer.irradiance(t) + params.log_eps)
        return np.exp(rendered[t]) - params.log_eps

    events, _ = simulate_events(render, 0.0, 0.3, params, np.random.default_rng(0))
    assert len(events) > 1000 and set(np.unique(events.p)) == {-1, 1}
    times = np.array(sorted(rendered))
    # rejected renders lie past the end of the accepted step, so the last render before an event and the
    # first at or after it are the step that produced it
    before = np.searchsorted(times, events.t, side="left") - 1
    after = before + 1
    x, y = events.x.astype(int), events.y.astype(int)
    change = np.array(
        [
            rendered[times[b]][yy, xx] - rendered[times[a]][yy, xx]
            for a, b, xx, yy in zip(before, after, x, y, strict=True)
        ]
    )
    assert np.mean(np.sign(change) == events.p) > 0.999


def test_depth_and_pose_carry_pixels_onto_the_same_texture(smoke_run):
    with Sequence.open(smoke_run / "data/rectified/mvsec/indoor_flying4.h5") as seq:
        i, j = 30, 42
        T = relative_pose(seq.pose_at(seq.depth_t[i])[0], seq.pose_at(seq.depth_t[j])[0])
        warp = warp_with_depth(seq.depth(i), seq.depth(j), seq.K, T, grid_pixels(seq.height, seq.width, 1))
        img0 = seq.image(i).astype(np.float32)
        img1 = seq.image(j).astype(np.float32)
    # stay off the black border that rectification leaves around the image
    inner = warp.visible & (img0[warp.pixels0[:, 1], warp.pixels0[:, 0]] > 0)
    p0 = warp.pixels0[inner]
    p1 = warp.pixels1[inner].astype(np.float32)
    assert len(p0) > 1000
    sampled = cv2.remap(img1, p1[:, 0].reshape(1, -1), p1[:, 1].reshape(1, -1), cv2.INTER_LINEAR)[0]
    error = np.abs(img0[p0[:, 1], p0[:, 0]] - sampled)
    shuffled = np.abs(img0[p0[:, 1], p0[:, 0]] - np.random.default_rng(0).permutation(sampled))
    assert np.median(error) < 6.0  # frame noise (std 2) and resampling
    assert np.median(error) < 0.25 * np.median(shuffled)


def _edge_scene() -> Scene:
    """An empty room: dark floor, bright walls, so the floor-wall edges are straight 3-D lines."""
    tile, pad = 8, 4
    atlas = np.concatenate([np.full((tile + 2 * pad,) * 2, v, np.float32) for v in (0.1, 0.9)], axis=1)
    texture = np.ones((1, 6), dtype=np.int64)
    texture[0, 4] = 0  # the floor (-z face)
    return Scene(
        lo=np.array([[-3.0, -3.0, 0.0]]),
        hi=np.array([[3.0, 3.0, 3.0]]),
        texture=texture,
        scale=np.ones((1, 6)),
        offset=np.zeros((1, 6, 2)),
        shade=np.ones((1, 6)),
        atlas=TextureAtlas(image=atlas, tile=tile, pad=pad, count=2),
        safe_lo=np.zeros(3),
        safe_hi=np.zeros(3),
    )


def _edge_rows(image: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Sub-pixel row of the dark/bright transition in each column (first crossing of mid-grey)."""
    rows = []
    for c in columns:
        profile = image[:, c].astype(np.float64)
        mid = (profile.max() + profile.min()) / 2
        k = int(np.flatnonzero((profile[:-1] > mid) & (profile[1:] <= mid))[0])
        rows.append(k + (profile[k] - mid) / (profile[k] - profile[k + 1]))
    return np.array(rows)


def _line_residual(xs: np.ndarray, ys: np.ndarray) -> float:
    fit = np.polyfit(xs, ys, 1)
    return float(np.abs(np.polyval(fit, xs) - ys).max())


def test_straight_edge_is_straight_after_rectification():
    calib = synthetic_calibration(CameraSpec())
    cam = calib.camera
    scene = _edge_scene()
    still = random_flight(np.random.default_rng(0), np.zeros(3), np.zeros(3), 1e-6, 0.0)
    flight = dataclasses.replace(
        still,
        centre=np.array([0.0, 0.0, 1.2]),
        amplitude=np.zeros((2, 3)),
        yaw0=0.0,
        yaw_rate=0.0,
        pitch0=np.deg2rad(-2.0),
        angle_amplitude=np.zeros(3),
    )
    rect = PinholeCamera(calib.P[:3, :3], cam.width, cam.height)
    raw = Renderer(scene, cam, rect, calib.R_rect, flight).irradiance(0.0)
    map_x, map_y = rectification_maps(calib)
    rectified = cv2.remap(raw, map_x, map_y, cv2.INTER_LINEAR)
    columns = np.arange(40, cam.width - 40, 6)
    raw_rows = _edge_rows(raw, columns)
    rect_rows = _edge_rows(rectified, columns)
    assert 40 < raw_rows.mean() < cam.height - 40  # the edge crosses the image away from the centre row
    assert _line_residual(columns, raw_rows) > 3.0  # the fisheye bends it (by about 7 px)
    # rectification straightens it, to within the half pixel that a one-ray-per-pixel hard edge allows
    assert _line_residual(columns, rect_rows) < 0.6
    # events at the last raw pixel row above the edge land on a line too (the rows sit half a pixel off it)
    xr, yr, keep = rectify_events(columns.astype(float), np.floor(raw_rows), calib, cam.width, cam.height)
    assert keep.all()
    assert _line_residual(xr, yr) < 0.8


@pytest.mark.parametrize("kind", ["indoor", "outdoor"])
def test_flights_move_like_indoor_flying_and_stay_clear_of_boxes(kind):
    """Peak speeds of about 0.2-1 m/s and tens of degrees per second, never inside a box or a wall."""
    for seed in range(3):
        scene = random_scene(np.random.default_rng([seed, 1]), kind, 10)
        flight = random_flight(np.random.default_rng([seed, 2]), scene.safe_lo, scene.safe_hi, 0.6, 30.0)
        dt = 0.01
        T = flight.pose(np.arange(0.0, 10.0, dt))
        speed = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / dt
        step = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
        rate = np.degrees(np.arccos(np.clip((np.trace(step, axis1=1, axis2=2) - 1) / 2, -1, 1))) / dt
        assert 0.2 < speed.max() < 1.0 and 10.0 < rate.max() < 60.0
        position = T[:, :3, 3]
        assert np.all((position > scene.lo[0]) & (position < scene.hi[0]))
        for lo, hi in zip(scene.lo[1:], scene.hi[1:], strict=True):
            assert not np.any(np.all((position > lo - 0.2) & (position < hi + 0.2), axis=1))
