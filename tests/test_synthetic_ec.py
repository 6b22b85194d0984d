"""Synthetic EC: a distorted DAVIS240C-like camera written in EC's text layout, read back and rectified."""

from __future__ import annotations

import numpy as np
import pytest

from einexus.data import ec
from einexus.data.camera import PinholeCamera
from einexus.data.rectify import Crop
from einexus.data.rectify_ec import rectify_ec
from einexus.data.render import Renderer, to_frame
from einexus.data.scene import random_scene
from einexus.data.sequence import Sequence
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic_ec import ECSequenceSpec, synthesize_ec_sequence, synthetic_ec_calibration
from einexus.data.trajectory import random_flight
from einexus.steps.ec_data import motion_of

DAVIS240C_K = (199.092366542, 198.82882047, 132.192071378, 110.712660011)
DAVIS240C_D = (-0.368436311798, 0.150947243557, -0.000296130534385, -0.000759431726241, 0.0)
SIM = SimulatorParams(contrast_pos=0.3, contrast_neg=0.3, step_quantile=0.995, min_step_s=1e-4)
SPEC = ECSequenceSpec(
    seed=5, intrinsics=DAVIS240C_K, distortion=DAVIS240C_D, width=96, height=72, duration_s=0.6, simulator=SIM
)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic_ec") / "shapes_rotation"
    figures = synthesize_ec_sequence(SPEC, out)
    return out, figures


def test_written_in_ecs_own_layout_with_poses_and_no_depth(folder):
    out, figures = folder
    assert sorted(p.name for p in out.iterdir()) == [
        "calib.txt",
        "events.txt",
        "groundtruth.txt",
        "images",
        "images.txt",
    ]
    calib = ec.read_calibration(out / "calib.txt")
    np.testing.assert_allclose(calib.K[0, 0], DAVIS240C_K[0] * 96 / 240)
    np.testing.assert_allclose(calib.distortion, DAVIS240C_D)
    raw = np.loadtxt(out / "events.txt")
    assert len(raw) == figures["num_events"] > 1000
    assert set(np.unique(raw[:, 3])) == {0.0, 1.0}  # EC's polarity, not +-1
    assert np.array_equal(raw[:, 1:3], np.round(raw[:, 1:3]))  # integer pixels of the distorted sensor
    events = ec.read_events(out / "events.txt", 96, 72)  # sorted, inside the sensor
    assert events.x.max() == 95 and events.y.max() == 71
    times, files = ec.read_image_list(out / "images.txt")
    assert len(times) == figures["num_frames"] == 15 and files[-1].name == "frame_00000014.png"
    assert ec.read_frame(files[0]).shape == (72, 96)
    pose_t, T_w_c = ec.read_groundtruth(out / "groundtruth.txt")
    assert len(pose_t) == 121 and pose_t[-1] == pytest.approx(0.6)
    np.testing.assert_allclose(np.linalg.det(T_w_c[:, :3, :3]), 1.0)


def test_the_same_spec_writes_the_same_files(folder, tmp_path):
    out, _ = folder
    synthesize_ec_sequence(SPEC, tmp_path / "again")
    for name in ("events.txt", "groundtruth.txt", "images.txt", "images/frame_00000007.png"):
        assert (tmp_path / "again" / name).read_bytes() == (out / name).read_bytes(), name


def test_undistorted_frames_are_the_pinhole_view_of_the_same_scene(folder, tmp_path):
    """Frames come from the distorted pixel grid; undistorting them must give what a pinhole camera with
    the same K sees, which only holds if rendering and undistortion agree on the distortion."""
    out, _ = folder
    counts = rectify_ec(out, "shapes_rotation", tmp_path / "seq.h5", Crop(), "synthetic", {})
    calib = synthetic_ec_calibration(SPEC)
    scene = random_scene(np.random.default_rng([SPEC.seed, 1]), "indoor", SPEC.num_boxes)
    flight = random_flight(
        np.random.default_rng([SPEC.seed, 2]), scene.safe_lo, scene.safe_hi, SPEC.speed, SPEC.rotation_dps
    )
    pinhole = Renderer(scene, PinholeCamera(calib.K, 96, 72), None, None, flight)
    inner = (slice(4, -4), slice(4, -4))
    rng = np.random.default_rng(0)  # draws noise of std 0: the reference frames are noise-free
    with Sequence.open(tmp_path / "seq.h5") as seq:
        assert not seq.has_depth and seq.num_events > 500
        times, files = ec.read_image_list(out / "images.txt")
        # the frame at t = 0 comes before the first event: dropped, so frame k is not files[k]
        assert seq.image_t[0] > 0 and counts["frames_dropped_outside_events"] >= 1
        assert len(seq.image_t) == counts["frames"] == len(times) - counts["frames_dropped_outside_events"]
        for k in (0, 7, len(seq.image_t) - 1):
            want = to_frame(pinhole.irradiance(seq.image_t[k]), 1.0, SPEC.gamma, 0.0, rng).astype(float)
            undistorted = np.abs(seq.image(k).astype(float) - want)[inner].mean()
            raw = files[int(np.flatnonzero(times == seq.image_t[k])[0])]
            distorted = np.abs(ec.read_frame(raw).astype(float) - want)[inner].mean()
            assert undistorted < 2.5 and undistorted < distorted / 2  # measured: 1.7-1.8 and 4.3-4.9
        np.testing.assert_allclose(seq.pose_at(0.3), flight.pose(np.array([0.3])), atol=1e-6)


@pytest.mark.parametrize(
    ("sequence", "motion"),
    [
        ("shapes_rotation", "rotation"),
        ("poster_translation", "translation"),
        ("boxes_6dof", "6dof"),
        ("hdr_boxes", "6dof"),
    ],
)
def test_motion_follows_the_sequence_name(sequence, motion):
    assert motion_of(sequence) == motion
