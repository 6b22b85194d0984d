"""Rectification of MVSEC-layout files into the normalized sequence, with and without a crop."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from einexus.data import mvsec
from einexus.data.rectify import Crop, rectify_mvsec
from einexus.data.sequence import Sequence
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic import CameraSpec, SequenceSpec, synthesize_sequence, synthetic_calibration


@pytest.fixture(scope="module")
def rectified(tmp_path_factory):
    """One small synthetic recording, rectified whole and with a crop."""
    d = tmp_path_factory.mktemp("rectify")
    files = mvsec.CalibrationFiles.in_dir(d, "indoor_flying")
    mvsec.write_calibration(files, synthetic_calibration(CameraSpec(width=64, height=48)))
    sim = SimulatorParams(step_quantile=0.995, min_step_s=1e-4, contrast_pos=0.3, contrast_neg=0.3)
    synthesize_sequence(
        SequenceSpec(seed=1, duration_s=1.5, simulator=sim),
        mvsec.read_calibration(files),
        d / "data.hdf5",
        d / "gt.hdf5",
    )
    crop = Crop(t_start=0.5, top=4, bottom=6, left=2, right=0, event_margin=0.2)
    for name, c in (("whole", Crop()), ("cropped", crop)):
        rectify_mvsec(
            d / "data.hdf5", d / "gt.hdf5", files, "indoor_flying1", d / f"{name}.h5", c, "synthetic", {}
        )
    return d, crop


def test_crop_cuts_pixels_and_time_and_moves_the_principal_point(rectified):
    d, crop = rectified
    with Sequence.open(d / "whole.h5") as whole, Sequence.open(d / "cropped.h5") as cut:
        assert (cut.width, cut.height) == (
            whole.width - crop.left - crop.right,
            whole.height - crop.top - crop.bottom,
        )
        assert np.allclose(cut.K[:2, 2], whole.K[:2, 2] - [crop.left, crop.top])
        assert cut.image_t[0] >= whole.image_t[0] + crop.t_start - 1e-9
        k = whole.nearest_image(cut.image_t[0])
        rows = slice(crop.top, whole.height - crop.bottom)
        cols = slice(crop.left, whole.width - crop.right)
        assert np.array_equal(cut.image(0), whole.image(k)[rows, cols])
        assert cut.first_event_t >= cut.image_t[0] - crop.event_margin - 1e-9
        ev = cut.events_between(cut.image_t[0], cut.image_t[-1])
        assert len(ev) > 0
        assert (
            ev.x.min() >= 0
            and ev.x.max() <= cut.width - 1
            and ev.y.min() >= 0
            and ev.y.max() <= cut.height - 1
        )
        ew = whole.events_between(cut.image_t[0], cut.image_t[-1])
        inside = (
            (ew.x >= crop.left)
            & (ew.x <= whole.width - 1 - crop.right)
            & (ew.y >= crop.top)
            & (ew.y <= whole.height - 1 - crop.bottom)
        )
        assert len(ev) == int(inside.sum())


def test_rectified_poses_are_those_of_the_rectified_camera(rectified):
    d, _ = rectified
    with Sequence.open(d / "whole.h5") as seq:
        calib = mvsec.read_calibration(mvsec.CalibrationFiles.in_dir(d, "indoor_flying"))
        with h5py.File(d / "gt.hdf5", "r") as gt:
            raw = gt[mvsec.POSE][0]
        # a point 2 m in front of the rectified camera, seen from the raw camera frame via R^T
        p_rect = np.array([0.1, -0.2, 2.0])
        world_via_rect = seq.T_w_c[0][:3, :3] @ p_rect + seq.T_w_c[0][:3, 3]
        world_via_raw = raw[:3, :3] @ (calib.R_rect.T @ p_rect) + raw[:3, 3]
        assert np.allclose(world_via_rect, world_via_raw)
