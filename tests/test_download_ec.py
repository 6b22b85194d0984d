"""The real EC source: a sequence's zip from the host (here a mirror folder), unpacked into EC's layout."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from einexus.data.download import MIRROR_ENV
from einexus.data.rectify import Crop
from einexus.data.rectify_ec import rectify_ec
from einexus.data.sequence import Sequence
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic_ec import ECSequenceSpec, synthesize_ec_sequence
from einexus.errors import DataError
from einexus.steps.download import download_ec_sequence_step

SPEC = ECSequenceSpec(
    seed=2,
    intrinsics=(199.1, 198.8, 132.2, 110.7),
    distortion=(-0.37, 0.15, 0.0, 0.0, 0.0),
    width=48,
    height=36,
    duration_s=0.3,
    simulator=SimulatorParams(contrast_pos=0.3, contrast_neg=0.3, step_quantile=0.995, min_step_s=1e-4),
)


def params(tmp_path):
    return {
        "ec": {"url": "https://rpg.ifi.uzh.ch/datasets/davis", "checksums": str(tmp_path / "lock.json")},
        "download": {"mirror": None, "retries": 0},
    }


def test_a_zipped_sequence_unpacks_into_the_folder_rectification_reads(tmp_path, monkeypatch):
    original = tmp_path / "made" / "shapes_rotation"
    synthesize_ec_sequence(SPEC, original)
    mirror = tmp_path / "mirror"
    mirror.mkdir()
    with zipfile.ZipFile(mirror / "shapes_rotation.zip", "w") as zf:  # EC's zips may hold a top folder
        for f in sorted(original.rglob("*")):
            if f.is_file():
                zf.write(f, f"shapes_rotation/{f.relative_to(original)}")
        zf.writestr("shapes_rotation/imu.txt", "0.0 0 0 0 0 0 0\n")  # not needed: left out
    monkeypatch.setenv(MIRROR_ENV, str(mirror))
    out = tmp_path / "raw" / "shapes_rotation"
    download_ec_sequence_step(params(tmp_path), "shapes_rotation", out)
    assert not (out / "imu.txt").exists()
    assert "shapes_rotation.zip" in json.loads((tmp_path / "lock.json").read_text())  # pinned
    for name in ("events.txt", "images.txt", "groundtruth.txt", "calib.txt", "images/frame_00000004.png"):
        assert (out / name).read_bytes() == (original / name).read_bytes(), name
    counts = rectify_ec(out, "shapes_rotation", tmp_path / "seq.h5", Crop(), "real", {})
    with Sequence.open(tmp_path / "seq.h5") as seq:
        assert seq.num_events > 100 and np.all(np.isfinite(seq.T_w_c))
        assert len(seq.image_t) == counts["frames"] == 8 - counts["frames_dropped_outside_events"] >= 6


def test_an_archive_without_a_needed_file_is_one_line(tmp_path, monkeypatch):
    mirror = tmp_path / "mirror"
    mirror.mkdir()
    with zipfile.ZipFile(mirror / "boxes_rotation.zip", "w") as zf:
        for name in ("events.txt", "images.txt", "calib.txt"):
            zf.writestr(name, "")
    monkeypatch.setenv(MIRROR_ENV, str(mirror))
    with pytest.raises(DataError) as err:
        download_ec_sequence_step(params(tmp_path), "boxes_rotation", tmp_path / "raw" / "boxes_rotation")
    assert str(err.value) == f"{tmp_path / 'raw' / 'boxes_rotation.zip'}: the archive has no groundtruth.txt"
    assert not (tmp_path / "raw" / "boxes_rotation").exists()
