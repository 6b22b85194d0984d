"""The Event Camera Dataset's text layout: real DAVIS240C events and calibration, undistortion, bad files."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import shared_file

from einexus.data.ec import (
    read_calibration,
    read_event_chunks,
    read_events,
    read_groundtruth,
    read_image_list,
    undistort_events,
    undistort_frame,
)
from einexus.errors import DataError

W, H = 240, 180


def test_real_events_read_with_their_conventions():
    events = read_events(shared_file("fixtures/ec_boxes_rotation/events.txt"), W, H)
    assert len(events) == 30_000
    assert events.t[0] == pytest.approx(13.582595999) and np.all(np.diff(events.t) >= 0)
    assert events.x.min() >= 0 and events.x.max() <= W - 1 and events.y.min() >= 0 and events.y.max() <= H - 1
    assert set(np.unique(events.p)) == {-1, 1}  # p = 0 (OFF) becomes -1
    first = shared_file("fixtures/ec_boxes_rotation/events.txt").read_text().splitlines()[2].split()
    assert (events.x[2], events.y[2], events.p[2]) == (float(first[1]), float(first[2]), -1)


def test_undistortion_agrees_with_opencv_called_directly():
    calib = read_calibration(shared_file("fixtures/ec_boxes_rotation/calib.txt"))
    assert calib.K[0, 0] == pytest.approx(199.092366542) and calib.distortion[0] == pytest.approx(
        -0.368436311798
    )
    events = read_events(shared_file("fixtures/ec_boxes_rotation/events.txt"), W, H)
    x, y = undistort_events(events, calib)
    raw = np.stack([events.x, events.y], 1).astype(np.float64)[:, None]
    want = cv2.undistortPoints(raw, calib.K, calib.distortion, P=calib.K)[:, 0]
    np.testing.assert_allclose(np.stack([x, y], 1), want, atol=1e-3)
    centre = np.hypot(events.x - calib.K[0, 2], events.y - calib.K[1, 2])
    moved = np.hypot(x - events.x, y - events.y)
    assert (
        moved[centre < 10].max() < 0.5 and moved[centre > 100].min() > 2
    )  # barrel distortion grows outwards
    frame = (np.indices((H, W)).sum(0) // 12 % 2 * 200).astype(np.uint8)
    # cv2.undistort interpolates with 1/32-px fixed-point maps, ours with float maps: edges differ a little
    diff = np.abs(undistort_frame(frame, calib).astype(int) - cv2.undistort(frame, calib.K, calib.distortion))
    assert diff.mean() < 0.5 and diff.max() <= 8


def test_trajectory_and_image_list(tmp_path):
    gt = tmp_path / "groundtruth.txt"
    gt.write_text("# t px py pz qx qy qz qw\n1.0 0.1 0.2 0.3 0 0 0 1\n2.0 0 0 0 0 0 0.7071068 0.7071068\n")
    t, poses = read_groundtruth(gt)
    np.testing.assert_allclose(t, [1.0, 2.0])
    np.testing.assert_allclose(poses[0, :3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(
        poses[1, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6
    )  # 90 deg about z
    images = tmp_path / "images.txt"
    images.write_text("1.0 images/frame_00000000.png\n1.05 images/frame_00000001.png\n")
    times, files = read_image_list(images)
    assert times.tolist() == [1.0, 1.05] and files[1] == tmp_path / "images/frame_00000001.png"


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("events.txt", "0.1 1 2 1\n0.2 1 2\n", "line 2 of the event list is not numeric"),
        ("events.txt", "0.2 1 2 1\n0.1 1 2 1\n", "line 2: events are not sorted by time"),
        ("events.txt", "0.1 1 2 2\n", "line 1: polarity is not 0 or 1"),
        ("events.txt", "0.1 240 2 1\n", "line 1: not a pixel of the 240x180 sensor"),
        ("events.txt", "t x y p\n", "not a event list table"),
        ("calib.txt", "199 198 132 110 -0.3 0.1 0 0\n", "calibration has 8 columns per line, expected 9"),
        ("groundtruth.txt", "1.0 0 0 0 0 0 0 0\n", "line 1: zero quaternion"),
        ("images.txt", "1.0\n", "line 1: expected 't images/<name>.png'"),
    ],
)
def test_malformed_files_are_one_line_errors(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    reader = {
        "events.txt": lambda p: read_events(p, W, H),
        "calib.txt": read_calibration,
        "groundtruth.txt": read_groundtruth,
        "images.txt": read_image_list,
    }[name]
    with pytest.raises(DataError, match=message) as err:
        reader(path)
    assert "\n" not in str(err.value) and str(err.value).startswith(str(path))
    with pytest.raises(DataError, match="missing"):
        reader(tmp_path / "absent" / name)


def test_event_chunks_are_checked_across_their_boundaries(tmp_path):
    path = tmp_path / "events.txt"
    path.write_text("0.1 1 2 1\n0.2 1 2 0\n0.3 3 4 1\n0.4 1 1 1\n0.5 0 0 0\n")
    chunks = list(read_event_chunks(path, W, H, chunk_lines=2))
    assert [len(c) for c in chunks] == [2, 2, 1]
    whole = read_events(path, W, H)
    assert np.concatenate([c.t for c in chunks]).tolist() == whole.t.tolist() == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert np.concatenate([c.p for c in chunks]).tolist() == [1, -1, 1, 1, -1]
    path.write_text("0.1 1 2 1\n0.2 1 2 0\n0.15 3 4 1\n0.3 1 1 1\n0.4 1 1 7\n")
    with pytest.raises(DataError, match="line 3: events are not sorted by time"):
        list(read_event_chunks(path, W, H, chunk_lines=2))
    path.write_text("0.1 1 2 1\n0.2 1 2 0\n0.3 3 4 1\n0.4 1 1 1\n0.5 1 1 7\n")
    with pytest.raises(DataError, match="line 5: polarity is not 0 or 1"):
        list(read_event_chunks(path, W, H, chunk_lines=2))
