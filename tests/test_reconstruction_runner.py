"""The recurrent runner (EVREAL's between-frames windows, its voxel normalisation), its file, the metrics."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch
from tiny_sequences import FRAME_T, H, W, write_tiny_sequence

from einexus.data.reconstructed import Reconstruction, write_reconstruction
from einexus.data.sequence import Sequence
from einexus.errors import DataError, EinexusError
from einexus.evaluate.reconstruction import reconstruction_metrics
from einexus.events import voxel_grid
from einexus.models.reconstruction import FireNet, Reconstructor, build_reconstructor
from einexus.reconstruct import (
    array_events,
    normalize_voxel,
    reconstruct,
    reconstruct_sequence,
    sequence_events,
    sequence_voxels,
    to_uint8,
    window_voxel,
)

torch.set_num_threads(1)


class Recorder(Reconstructor):
    """Returns a constant image and keeps every input and state it was given."""

    name = display_name = "recorder"
    normalize_voxels = True

    def __init__(self) -> None:
        super().__init__()
        self.scale = torch.nn.Parameter(torch.ones(()))
        self.inputs: list[torch.Tensor] = []
        self.states: list = []

    def step(self, voxel, state):
        self.inputs.append(voxel.clone())
        self.states.append(state)
        return self.scale * torch.full_like(voxel[:, :1], 0.25), len(self.inputs)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_sequence(tmp_path_factory.mktemp("recon") / "tiny.h5", "tiny", seed=3)


def test_normalisation_is_evreal_population_std_over_nonzero_cells():
    rng = np.random.default_rng(0)
    grid = np.where(rng.random((5, 6, 7)) < 0.3, rng.normal(0.4, 2.0, (5, 6, 7)), 0).astype(np.float32)
    values = grid[grid != 0].astype(np.float64)
    expected = np.zeros_like(grid)
    expected[grid != 0] = (values - values.mean()) / values.std()  # np.std: population, as EVREAL's formula
    np.testing.assert_allclose(normalize_voxel(grid.copy()), expected, rtol=1e-5, atol=1e-6)
    assert not normalize_voxel(np.zeros((5, 2, 2), np.float32)).any()
    x, y = rng.uniform(0, 6, 40), rng.uniform(0, 5, 40)
    t, p = np.sort(rng.random(40)), rng.choice([-1, 1], 40)
    ours = window_voxel((x, y, t, p), 5, 6, 7, normalize=True)
    sample_std = voxel_grid(x, y, t, p, 5, 6, 7, normalize=True)  # the package default: n - 1
    n = np.count_nonzero(ours)
    np.testing.assert_allclose(sample_std, ours * np.sqrt((n - 1) / n), rtol=1e-4, atol=1e-6)


def test_windows_are_between_frames_and_the_state_is_threaded(tiny):
    model = Recorder()
    with Sequence.open(tiny) as seq:
        frames, times = reconstruct_sequence(model, seq, progress=False)
        events = seq.events_between(-np.inf, np.inf)
    assert frames.shape == (len(FRAME_T), H, W) and frames.dtype == np.float32
    np.testing.assert_array_equal(times, FRAME_T)
    np.testing.assert_allclose(frames, 0.25)
    assert model.states == [None, *range(1, len(FRAME_T))]  # reset once, then carried
    assert not model.inputs[0].any()  # frame 0: nothing before it, an empty grid (EVREAL)
    for k in range(1, len(FRAME_T)):
        keep = (events.t >= FRAME_T[k - 1]) & (events.t < FRAME_T[k])
        window = (events.x[keep], events.y[keep], events.t[keep], events.p[keep])
        expected = window_voxel(window, 5, H, W, normalize=True)
        np.testing.assert_array_equal(model.inputs[k][0, :, :H, :W].numpy(), expected)
    assert model.inputs[-1].any()


def test_arrays_and_sequence_give_the_same_frames(tiny):
    torch.manual_seed(0)
    model = FireNet()
    with Sequence.open(tiny) as seq:
        from_file, _ = reconstruct_sequence(model, seq, as_uint8=True, progress=False)
        voxels = sequence_voxels(sequence_events(seq), seq.image_t, 5, H, W, normalize=True)
        ev = seq.events_between(-np.inf, np.inf)
    from_arrays, _ = reconstruct(model, array_events(ev.x, ev.y, ev.t, ev.p), FRAME_T, H, W, progress=False)
    assert from_file.dtype == np.uint8
    np.testing.assert_array_equal(from_file, to_uint8(from_arrays))
    assert voxels.shape == (len(FRAME_T), 5, H, W)
    with torch.no_grad():
        state, outputs = None, []
        for v in voxels:
            image, state = model(torch.from_numpy(v)[None], state)
            outputs.append(image[0, 0].numpy())
    np.testing.assert_allclose(np.stack(outputs), from_arrays, atol=1e-6)


def test_unsorted_times_are_refused():
    model = build_reconstructor("firenet")
    events = array_events(np.zeros(2), np.zeros(2), np.array([0.0, 1.0]), np.ones(2))
    with pytest.raises(EinexusError, match="image timestamps must be sorted"):
        reconstruct(model, events, np.array([0.5, 0.2]), 8, 8, progress=False)
    with pytest.raises(EinexusError, match="event timestamps must be sorted"):
        array_events(np.zeros(2), np.zeros(2), np.array([1.0, 0.0]), np.ones(2))


def test_written_file_holds_uint8_frames_times_and_labels(tmp_path):
    frames = to_uint8(np.array([[[0.0, 0.5], [1.0, 0.999]]], np.float32))
    path = tmp_path / "out" / "seq.h5"
    write_reconstruction(path, frames, [2.5], "firenet", "official (x)", "seq")
    with h5py.File(path) as f:
        assert f["images/data"].dtype == np.uint8
        np.testing.assert_array_equal(f["images/data"][0], [[0, 128], [255, 255]])
        np.testing.assert_array_equal(f["images/t"][:], [2.5])
        assert {k: f.attrs[k] for k in ("method", "weights_source", "sequence")} == {
            "method": "firenet",
            "weights_source": "official (x)",
            "sequence": "seq",
        }
    assert sorted(p.name for p in path.parent.iterdir()) == ["seq.h5"]  # no temporary file left
    with Reconstruction.open(path, np.array([2.5])) as rec:
        assert (rec.method, rec.weights_source, rec.sequence) == ("firenet", "official (x)", "seq")
        np.testing.assert_array_equal(rec.image(0), frames[0])
    with pytest.raises(DataError, match="frame times do not match the sequence's 2"):
        Reconstruction.open(path, np.array([2.5, 3.0]))
    with pytest.raises(DataError, match=r"expected uint8 frames \[N, H, W\] for 2 times"):
        write_reconstruction(path, frames, [1.0, 2.0], "firenet", "x", "seq")


def test_metrics_follow_their_definitions():
    rng = np.random.default_rng(0)
    reference = rng.random((32, 32)).astype(np.float32)
    same = reconstruction_metrics(reference, reference)
    assert same["mse"].tolist() == [0.0] and same["ssim"][0] == pytest.approx(1.0)
    assert reconstruction_metrics(np.full((16, 16), 0.5), np.zeros((16, 16)))["mse"][0] == pytest.approx(0.25)
    clipped = reconstruction_metrics(np.full((16, 16), 255, np.uint8), np.full((16, 16), 2.0))
    assert clipped["mse"][0] == 0.0  # uint8 / 255; floats clipped to [0, 1]
    noisy = np.clip(reference + rng.normal(0, 0.2, reference.shape), 0, 1)
    per_frame = reconstruction_metrics(np.stack([reference, noisy]), np.stack([reference, reference]))
    assert per_frame["mse"][0] == 0 and per_frame["mse"][1] > 0.01
    assert per_frame["ssim"][0] == pytest.approx(1.0) and per_frame["ssim"][1] < 0.9
    with pytest.raises(EinexusError, match="must both be"):
        reconstruction_metrics(np.zeros((2, 4, 4)), np.zeros((2, 4, 5)))
