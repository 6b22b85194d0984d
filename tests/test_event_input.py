"""A student reads its window in every evaluation as distillation reads it (``einexus.event_input``)."""

from __future__ import annotations

import numpy as np
import torch
from tiny_sequences import save_tiny_models, write_tiny_sequence

from einexus.data.sequence import Sequence
from einexus.event_input import EventInput, event_window
from einexus.features import DetectionConfig, extract_features, student_input, student_window_features
from einexus.models.student_io import load_student

torch.set_num_threads(1)


def test_a_window_ends_at_its_time_and_lasts_dt_ms():
    assert event_window(1.5, 500) == (1.0, 1.5)
    assert EventInput("voxel", 3, 250).window(2.0) == (1.75, 2.0)


def test_the_evaluation_gives_the_student_the_tensor_and_mask_of_distillation(tmp_path):
    path = write_tiny_sequence(tmp_path / "tiny.h5", "tiny", seed=0)
    info = save_tiny_models(tmp_path, num_bins=3)
    student, _ = load_student(tmp_path / "student.pt")
    detection = DetectionConfig(k=64, event_mask_quirk=True)
    event_input = student_input(info, 200, detection)
    assert event_input == EventInput("voxel", 3, 200, mask_quirk=True)
    with Sequence.open(path) as seq:
        t = float(seq.image_t[6])
        tensor, mask = event_input.tensor_and_mask(seq, t)  # what LFD's views and validation read
        ours, count = student_window_features(student, event_input, seq, t, detection)
        assert count == len(seq.events_between(*event_window(t, 200))) > 0
    with torch.inference_mode():
        out = student(torch.from_numpy(tensor)[None])
    expected = extract_features(
        out, student.stride, detection.k, detection.border, detection.nms_radius, mask=torch.from_numpy(mask)
    )
    assert len(ours) > 0
    np.testing.assert_array_equal(ours.keypoints, expected.keypoints)
    np.testing.assert_array_equal(ours.descriptors, expected.descriptors)
