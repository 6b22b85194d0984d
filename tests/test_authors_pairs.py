"""The authors' MVSEC-RPE pairs: the package's copy of their indices, counted in the raw depth frames."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file
from tiny_sequences import write_mvsec_like

from einexus.authors_pairs import authors_indices, authors_pairs, authors_sequences
from einexus.benchmark import PairParams
from einexus.data.sequence import Sequence
from einexus.errors import DataError, EinexusError
from einexus.geometry import relative_pose
from einexus.pairs_file import PAIR_FILE_COLUMNS, pair_pose

PARAMS = PairParams(num_pairs=1, event_dt_s=0.4, pairs="authors")
FIRST_INSIDE = 2  # write_mvsec_like: raw depth frames from 2 on lie inside the pose range
FIRST_KEPT = 9  # the rectified files lack raw depth frames 0..8, 2..8 of which the authors counted


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Fake indoor_flying4 and outdoor_day1 just long enough for the authors' indices."""
    d = tmp_path_factory.mktemp("authors")
    out = []
    for name in ("indoor_flying4", "outdoor_day1"):
        need = int(authors_indices(name).max()) + 1 + 20 + 40 + 4  # + the 4 raw frames outside the poses
        write_mvsec_like(d / f"{name}.h5", d / f"{name}_gt.hdf5", name, need, FIRST_KEPT)
        out.append((d / f"{name}.h5", d / f"{name}_gt.hdf5"))
    return out


def test_the_package_holds_its_own_copy_of_the_published_files():
    assert authors_sequences() == ("indoor_flying4", "outdoor_day1")
    for name, rows in (("indoor_flying4", 30), ("outdoor_day1", 570)):
        indices = authors_indices(name)
        assert indices.shape == (rows, 2) and np.all(indices[:, 0] < indices[:, 1])
        published = shared_file(f"reference/authors_pairs/{name}_final_indices.txt")
        assert np.array_equal(indices, np.loadtxt(published, dtype=np.int64))


def test_the_600_pairs_are_the_authors_indices_in_the_raw_depth_frames(recordings):
    with Sequence.open(recordings[0][0]) as indoor, Sequence.open(recordings[1][0]) as outdoor:
        pairs, stats = authors_pairs([(indoor, recordings[0][1]), (outdoor, recordings[1][1])], PARAMS)
        assert list(pairs.columns) == PAIR_FILE_COLUMNS
        assert len(pairs) == stats["num_pairs"] == 600
        for seq in (indoor, outdoor):
            rows = pairs[pairs["sequence"] == seq.name]
            indices = authors_indices(seq.name)
            want = indices[np.lexsort((indices[:, 1], indices[:, 0]))]  # the file is sorted by view0, view1
            # authors' index k is raw depth frame FIRST_INSIDE + 20 + k, stored at file index - FIRST_KEPT
            shift = FIRST_INSIDE + 20 - FIRST_KEPT
            assert np.array_equal(rows[["view0", "view1"]].to_numpy(), want + shift)
            assert np.array_equal(rows["image0_index"], rows["view0"])  # the frame 10 ms after the depth
            assert np.allclose(rows["event_t"], seq.image_t[rows["view0"]])
            for row in rows.head(5).to_dict("records"):
                T = seq.pose_at(seq.depth_t[[row["view0"], row["view1"]]])
                assert np.allclose(pair_pose(row), relative_pose(T[0], T[1]))
                assert 0.0 <= row["overlap"] <= 1.0


def test_a_short_recording_is_one_line_naming_its_raw_file(tmp_path):
    write_mvsec_like(tmp_path / "indoor_flying4.h5", tmp_path / "gt.hdf5", "indoor_flying4", 300, 0)
    with Sequence.open(tmp_path / "indoor_flying4.h5") as seq, pytest.raises(DataError) as err:
        authors_pairs([(seq, tmp_path / "gt.hdf5")], PARAMS)
    message = str(err.value)
    assert message.startswith(str(tmp_path / "gt.hdf5")) and "\n" not in message
    assert "has 236 depth frames" in message and "index up to 248" in message and "too short" in message


def test_a_pair_cut_from_the_rectified_file_is_an_error_naming_it(tmp_path):
    # the rectified file starts at raw frame 40: the authors' pair (17, 105) uses raw frame 39
    write_mvsec_like(tmp_path / "indoor_flying4.h5", tmp_path / "gt.hdf5", "indoor_flying4", 320, 40)
    with Sequence.open(tmp_path / "indoor_flying4.h5") as seq, pytest.raises(DataError) as err:
        authors_pairs([(seq, tmp_path / "gt.hdf5")], PARAMS)
    assert str(err.value).startswith(f"{tmp_path / 'indoor_flying4.h5'}: has no depth frame at t=")


def test_a_sequence_without_published_indices_is_refused(tmp_path):
    write_mvsec_like(tmp_path / "indoor_flying1.h5", tmp_path / "gt.hdf5", "indoor_flying1", 80, 0)
    with Sequence.open(tmp_path / "indoor_flying1.h5") as seq, pytest.raises(EinexusError) as err:
        authors_pairs([(seq, tmp_path / "gt.hdf5")], PARAMS)
    assert "no MVSEC-RPE pairs for 'indoor_flying1'" in str(err.value)
