"""Training the reconstruction baselines: windows drawn by seed, the loss falls, a resume is exact."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tiny_sequences import H, W, write_tiny_sequence

from einexus.data.sequence import Sequence
from einexus.errors import EinexusError
from einexus.models.reconstruction import build_reconstructor
from einexus.reconstruct import sequence_events, sequence_voxels
from einexus.train.reconstruction import (
    ReconstructionParams,
    TrainingSequence,
    draw_batch,
    train_reconstructor,
    window_loss,
)

torch.set_num_threads(1)
PARAMS = ReconstructionParams(
    steps=4, batch=2, window=2, lr=1e-3, crop=16, loss="l1", temporal_weight=0.5, checkpoint_every=2
)


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    out = []
    for seed in (0, 1):
        path = write_tiny_sequence(tmp_path_factory.mktemp("train") / f"s{seed}.h5", f"s{seed}", seed=seed)
        with Sequence.open(path) as seq:
            voxels = sequence_voxels(sequence_events(seq), seq.image_t, 5, H, W, normalize=False)
            frames = np.stack([seq.image(i) for i in range(len(seq.image_t))])
        out.append(TrainingSequence(voxels, frames))
    return out


def test_batches_are_seeded_cropped_windows(sequences):
    voxels, frames = draw_batch(sequences, PARAMS, seed=0, step=5)
    assert voxels.shape == (2, 2, 5, 16, 16) and frames.shape == (2, 2, 1, 16, 16)
    assert frames.dtype == torch.float32 and 0 <= frames.min() and frames.max() <= 1
    again = draw_batch(sequences, PARAMS, seed=0, step=5)
    assert torch.equal(voxels, again[0]) and torch.equal(frames, again[1])
    assert not torch.equal(frames, draw_batch(sequences, PARAMS, seed=0, step=6)[1])


def test_a_few_steps_lower_the_loss(sequences, tmp_path):
    torch.manual_seed(0)
    model = build_reconstructor("e2vid_plus")
    held_out = draw_batch(sequences, dataclasses.replace(PARAMS, batch=4), seed=1, step=0)

    def loss() -> float:
        with torch.no_grad():
            return float(window_loss(model, *held_out, PARAMS.loss, PARAMS.temporal_weight)["total"])

    before = loss()
    params = dataclasses.replace(PARAMS, steps=6, checkpoint_every=6, lr=3e-3)
    logged = []
    last = train_reconstructor(model, sequences, params, 0, tmp_path / "ckpt.pt", {}, logged.extend)
    after = loss()
    print(f"held-out loss {before:.4f} -> {after:.4f}")
    assert after < 0.8 * before, (before, after)
    assert [step for step, _ in logged] == list(range(1, 7)) and set(last) == {
        "loss",
        "loss_reconstruction",
        "loss_temporal",
    }


def test_ssim_loss_trains_too(sequences):
    torch.manual_seed(0)
    model = build_reconstructor("e2vid_plus")
    voxels, frames = draw_batch(sequences, PARAMS, seed=0, step=0)
    losses = window_loss(model, voxels, frames, "ssim", 0.0)
    losses["total"].backward()
    assert 0 < float(losses["reconstruction"].detach()) <= 1 and float(losses["temporal"].detach()) > 0
    assert model.unetrecurrent.head.conv2d.weight.grad.abs().sum() > 0


class Interrupted(Exception):
    pass


def test_a_resumed_run_ends_with_the_uninterrupted_weights(sequences, tmp_path):
    torch.manual_seed(0)
    straight = build_reconstructor("hypere2vid")
    straight_log = []
    train_reconstructor(straight, sequences, PARAMS, 7, tmp_path / "a.pt", {"run": "x"}, straight_log.extend)

    def stop_after_first_checkpoint(rows):
        resumed_log.extend(rows)
        raise Interrupted

    torch.manual_seed(0)
    resumed_log: list = []
    with pytest.raises(Interrupted):
        train_reconstructor(
            build_reconstructor("hypere2vid"),
            sequences,
            PARAMS,
            7,
            tmp_path / "b.pt",
            {"run": "x"},
            stop_after_first_checkpoint,
        )
    torch.manual_seed(123)  # another initialisation: the checkpoint must replace it
    resumed = build_reconstructor("hypere2vid")
    train_reconstructor(resumed, sequences, PARAMS, 7, tmp_path / "b.pt", {"run": "x"}, resumed_log.extend)
    assert [s for s, _ in resumed_log] == [s for s, _ in straight_log] == [1, 2, 3, 4]
    assert resumed_log == straight_log
    for key, value in straight.state_dict().items():
        assert torch.equal(resumed.state_dict()[key], value), key
    # another learning rate: the finished checkpoint is set aside and all four steps are trained again
    finished = (tmp_path / "b.pt").read_bytes()
    changed_log: list = []
    other = dataclasses.replace(PARAMS, lr=1e-2)
    train_reconstructor(resumed, sequences, other, 7, tmp_path / "b.pt", {"run": "x"}, changed_log.extend)
    assert [s for s, _ in changed_log] == [1, 2, 3, 4]
    assert (tmp_path / "b.pt.stale").read_bytes() == finished


def test_bad_training_inputs_are_one_line(sequences, tmp_path):
    model, ckpt = build_reconstructor("firenet"), tmp_path / "never_written.pt"
    with pytest.raises(EinexusError, match="loss must be one of l1, ssim"):
        train_reconstructor(model, sequences, dataclasses.replace(PARAMS, loss="lpips"), 0, ckpt, {}, print)
    short = TrainingSequence(sequences[0].voxels[:1], sequences[0].frames[:1])
    with pytest.raises(EinexusError, match="training sequence 0 is 1 steps long, shorter than a window of 2"):
        train_reconstructor(model, [short], PARAMS, 0, ckpt, {}, print)
    mismatched = TrainingSequence(sequences[0].voxels, sequences[0].frames[:, :10])
    with pytest.raises(EinexusError, match="training sequence 0: voxels"):
        train_reconstructor(model, [mismatched], PARAMS, 0, ckpt, {}, print)
    assert not ckpt.exists()
