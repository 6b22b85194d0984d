"""EC folders -> the normalized sequence, on the real DAVIS240C events and calibration (frames and poses are
made up around them: the fixture has none), and malformed folders as one-line errors."""

from __future__ import annotations

import shutil

import cv2
import h5py
import numpy as np
import pytest
from conftest import shared_file
from scipy.spatial.transform import Rotation

from einexus.benchmark import SequenceViews
from einexus.data import ec
from einexus.data.rectify import Crop
from einexus.data.rectify_ec import rectify_ec
from einexus.data.sequence import Sequence
from einexus.errors import DataError

W, H = 240, 180
FRAME_T = np.array([13.5835, 13.5865, 13.5895, 13.5925, 13.5955])  # inside the events, 13.5826 .. 13.5959 s
POSE_T = np.array([13.5, 13.6, 13.7])
QUATERNIONS = Rotation.from_euler("xyz", [[0, 0, 0], [10, 0, 5], [0, 20, 0]], degrees=True).as_quat()


def ec_folder(root, frame_t=FRAME_T, pose_t=POSE_T):
    """A complete EC folder: the fixture's events and calibration, patterned frames, three poses."""
    root.mkdir(parents=True, exist_ok=True)
    for name in ("events.txt", "calib.txt"):
        shutil.copy(shared_file(f"fixtures/ec_boxes_rotation/{name}"), root / name)
    frames = np.stack(
        [(np.indices((H, W)).sum(0) // (8 + k) % 2 * 180 + 20).astype(np.uint8) for k in range(len(frame_t))]
    )
    ec.write_frames(root, frame_t, frames)
    lines = [
        f"{t} 0.1 {0.2 * k} 1.0 {' '.join(map(str, q))}"
        for k, (t, q) in enumerate(zip(pose_t, QUATERNIONS, strict=True))
    ]
    (root / "groundtruth.txt").write_text("# timestamp px py pz qx qy qz qw\n" + "\n".join(lines) + "\n")
    return root


@pytest.fixture(scope="module")
def rectified(tmp_path_factory):
    folder = ec_folder(tmp_path_factory.mktemp("ec") / "boxes_rotation")
    # small chunks: the events cross chunk boundaries as a real recording's tens of millions do
    counts = rectify_ec(folder, "boxes_rotation", folder / "seq.h5", Crop(), "real", {"seed": "0"}, 7_000)
    return folder, counts


def _direct(folder):
    """The fixture undistorted by OpenCV called directly, and which of it lands inside the frame (and, as
    rectification keeps events up to the last frame only, comes no later than that frame)."""
    calib = ec.read_calibration(folder / "calib.txt")
    t, x, y, p = np.loadtxt(folder / "events.txt").T
    moved = cv2.undistortPoints(np.stack([x, y], 1)[:, None], calib.K, calib.distortion, P=calib.K)[:, 0]
    inside = (moved[:, 0] >= 0) & (moved[:, 0] <= W - 1) & (moved[:, 1] >= 0) & (moved[:, 1] <= H - 1)
    last_frame_t = ec.read_image_list(folder / "images.txt")[0][-1]
    return calib, t, p, moved, inside & (t <= last_frame_t)


def test_events_are_undistorted_exactly_as_opencv_does(rectified):
    folder, counts = rectified
    calib, t, p, moved, inside = _direct(folder)
    assert counts["events_in"] == 30_000 and counts["events_kept"] == int(inside.sum())
    assert 20_000 < counts["events_kept"] < 26_000  # barrel distortion: the stretched corners leave the frame
    with Sequence.open(folder / "seq.h5") as seq:
        ev = seq.events_between(-np.inf, np.inf)
        assert len(ev) == seq.num_events == counts["events_kept"]
        np.testing.assert_allclose(np.stack([ev.x, ev.y], 1), moved[inside], atol=1e-4)
        assert ev.x.min() >= 0 and ev.x.max() <= W - 1 and ev.y.min() >= 0 and ev.y.max() <= H - 1
        np.testing.assert_array_equal(ev.t, t[inside])
        np.testing.assert_array_equal(ev.p, np.where(p[inside] == 1, 1, -1))  # 0 (OFF) is -1
        assert set(np.unique(ev.p)) == {-1, 1}
        assert np.array_equal(seq.K, calib.K) and (seq.width, seq.height) == (W, H)


def test_frames_poses_and_no_depth(rectified):
    folder, counts = rectified
    calib = ec.read_calibration(folder / "calib.txt")
    _, files = ec.read_image_list(folder / "images.txt")
    with Sequence.open(folder / "seq.h5") as seq:
        assert counts["frames"] == len(seq.image_t) == 5 and np.allclose(seq.image_t, FRAME_T)
        maps = cv2.initUndistortRectifyMap(calib.K, calib.distortion, None, calib.K, (W, H), cv2.CV_32FC1)
        raw = cv2.imread(str(files[2]), cv2.IMREAD_GRAYSCALE)
        assert np.array_equal(seq.image(2), cv2.remap(raw, *maps, cv2.INTER_LINEAR))
        assert not np.array_equal(seq.image(2), raw)
        assert np.array_equal(seq.pose_t, POSE_T)
        np.testing.assert_allclose(
            seq.T_w_c[:, :3, :3], Rotation.from_quat(QUATERNIONS).as_matrix(), atol=1e-12
        )
        np.testing.assert_allclose(seq.T_w_c[2, :3, 3], [0.1, 0.4, 1.0])
        np.testing.assert_allclose(seq.pose_at(13.55)[0, :3, 3], [0.1, 0.1, 1.0])  # interpolated
        assert not seq.has_depth and len(seq.depth_t) == 0
        with pytest.raises(DataError, match="holds no depth"):
            seq.depth(0)
        with pytest.raises(DataError, match="has no depth: MVSEC-RPE pairs need depth"):
            SequenceViews(seq, 0.04)


def test_a_crop_cuts_time_and_pixels_and_moves_the_principal_point(rectified, tmp_path):
    folder, _ = rectified
    crop = Crop(t_start=0.005, top=10, bottom=4, left=6, right=2, event_margin=0.001)
    counts = rectify_ec(folder, "boxes_rotation", tmp_path / "cut.h5", crop, "real", {})
    calib, t, _, moved, _ = _direct(folder)
    x, y = moved[:, 0] - crop.left, moved[:, 1] - crop.top
    w, h = W - crop.left - crop.right, H - crop.top - crop.bottom
    early = t < FRAME_T[0] + crop.t_start - crop.event_margin
    assert 1000 < early.sum() < 29_000  # the time cut bites
    late = t > FRAME_T[-1]  # after the last frame: not kept either
    want = ~early & ~late & (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    with Sequence.open(tmp_path / "cut.h5") as cut, Sequence.open(folder / "seq.h5") as whole:
        assert counts["events_kept"] == cut.num_events == int(want.sum())
        assert (cut.width, cut.height) == (w, h)
        np.testing.assert_allclose(cut.K[:2, 2], calib.K[:2, 2] - [crop.left, crop.top])
        assert np.array_equal(cut.image_t, FRAME_T[2:])
        assert np.array_equal(
            cut.image(0), whole.image(2)[crop.top : H - crop.bottom, crop.left : W - crop.right]
        )


def _unsorted_poses(folder):
    text = (folder / "groundtruth.txt").read_text().replace("13.7 ", "13.55 ")
    (folder / "groundtruth.txt").write_text(text)
    return folder / "groundtruth.txt", "needs at least 2 poses, at strictly increasing times"


def _small_frame(folder):
    cv2.imwrite(str(folder / "images/frame_00000003.png"), np.zeros((H - 1, W), np.uint8))
    return folder / "images/frame_00000003.png", "frame is 240x179, the first frame is 240x180"


def _missing_frame(folder):
    (folder / "images/frame_00000001.png").unlink()
    return folder / "images/frame_00000001.png", "missing frame"


def _unsorted_frames(folder):
    lines = (folder / "images.txt").read_text().splitlines()
    (folder / "images.txt").write_text("\n".join([lines[1], lines[0], *lines[2:]]) + "\n")
    return folder / "images.txt", "frame times are not sorted"


def _no_calibration(folder):
    (folder / "calib.txt").unlink()
    return folder / "calib.txt", "missing calibration"


def _late_event(folder):
    with open(folder / "events.txt", "a") as f:
        f.write("13.6 12 300 1\n")
    return folder / "events.txt", "line 30001: not a pixel of the 240x180 sensor"


@pytest.mark.parametrize(
    "damage", [_unsorted_poses, _small_frame, _missing_frame, _unsorted_frames, _no_calibration, _late_event]
)
def test_a_malformed_folder_is_one_line_naming_the_file(tmp_path, damage):
    folder = ec_folder(tmp_path / "seq")
    path, message = damage(folder)
    with pytest.raises(DataError) as err:
        rectify_ec(folder, "seq", tmp_path / "out.h5", Crop(), "real", {}, 7_000)
    assert str(err.value) == f"{path}: {message}"
    assert not (tmp_path / "out.h5").exists() and not list(tmp_path.glob(".out.h5.*"))


def test_frames_outside_the_events_or_the_poses_are_dropped_and_counted(tmp_path, caplog):
    # one frame before the first event (and the first pose), one before the first pose only, two after the
    # last event: a recording whose frames outlast its events, and whose trajectory starts late
    frame_t = np.array([13.5805, *FRAME_T, 13.5985, 13.6015])
    folder = ec_folder(tmp_path / "late", frame_t, np.array([13.584, 13.65, 13.7]))
    counts = rectify_ec(folder, "boxes_rotation", tmp_path / "seq.h5", Crop(), "real", {}, 7_000)
    assert counts["frames_dropped_outside_events"] == 3 and counts["frames_dropped_outside_poses"] == 2
    assert counts["frames"] == 4
    calib = ec.read_calibration(folder / "calib.txt")
    _, files = ec.read_image_list(folder / "images.txt")
    with Sequence.open(tmp_path / "seq.h5") as seq:
        assert np.array_equal(seq.image_t, FRAME_T[1:])
        for k in range(4):  # frame k of the file is the k-th kept frame, files[k + 2]
            assert np.array_equal(seq.image(k), ec.undistort_frame(ec.read_frame(files[k + 2]), calib))
            assert len(seq.events_between(seq.image_t[k] - 0.002, seq.image_t[k])) > 0
        assert seq.pose_t[0] <= seq.image_t[0] and seq.image_t[-1] <= seq.pose_t[-1]
    with h5py.File(tmp_path / "seq.h5") as f:
        assert f.attrs["frames_dropped_outside_events"] == 3 and f.attrs["frames_dropped_outside_poses"] == 2
    [record] = [r for r in caplog.records if r.name == "einexus.data.rectify_ec"]
    assert record.getMessage() == (
        "rectify ec boxes_rotation: dropped 4 of 8 frames: 3 outside the events [13.582596, 13.595875] s, "
        "2 outside the poses [13.584000, 13.700000] s"
    )


def test_a_recording_with_no_frame_inside_its_events_is_one_line(tmp_path):
    folder = ec_folder(tmp_path / "seq", FRAME_T + 0.1)
    with pytest.raises(DataError) as err:
        rectify_ec(folder, "seq", tmp_path / "out.h5", Crop(), "real", {}, 7_000)
    assert str(err.value) == (
        f"{folder / 'images.txt'}: no frame lies inside both the events [13.582596, 13.595875] s "
        "and the poses [13.500000, 13.700000] s"
    )
    assert not (tmp_path / "out.h5").exists() and not list(tmp_path.glob(".out.h5.*"))
