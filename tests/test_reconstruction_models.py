"""The event-to-video networks: sizes, recurrence, padding, the official FireNet file, the weight loader."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import shared_file

from einexus.errors import DataError, EinexusError
from einexus.models.checkpoints import count_parameters
from einexus.models.reconstruction import (
    RECONSTRUCTION_METHODS,
    build_reconstructor,
    load_reconstructor,
    save_reconstructor,
)
from einexus.models.reconstruction_dynamic import fourier_bessel_bases

torch.set_num_threads(1)
METHODS = tuple(RECONSTRUCTION_METHODS)


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    return {name: build_reconstructor(name).eval() for name in METHODS}


@pytest.mark.parametrize(
    "name, published",
    [("firenet", 38e3), ("e2vid_plus", 10.71e6), ("hypere2vid", 10.15e6)],  # papers
)
def test_parameter_counts_match_the_papers(models, name, published):
    count = count_parameters(models[name])
    assert abs(count - published) / published < 0.005 if published > 1e6 else abs(count - published) < 500
    if name == "firenet":
        assert count == 37777  # the sum over EVREAL's released state dict


@pytest.mark.parametrize("name", METHODS)
@pytest.mark.parametrize("size", [(180, 240), (260, 346)])  # DAVIS240C, DAVIS346: not multiples of 8 or 16
def test_sensor_sizes_round_trip(models, name, size):
    torch.manual_seed(1)
    with torch.no_grad():
        image, _ = models[name](torch.randn(1, 5, *size), None)
    assert image.shape == (1, 1, *size)
    assert torch.isfinite(image).all() and image.min() >= 0 and image.max() <= 1


@pytest.mark.parametrize("name", METHODS)
def test_the_state_carries_over(models, name):
    torch.manual_seed(1)
    voxel = torch.randn(2, 5, 45, 61)
    with torch.no_grad():
        first, state = models[name](voxel, None)
        second, _ = models[name](voxel, state)
        alone, _ = models[name](voxel[1:], None)
    assert (second - first).abs().max() > 1e-4  # same input, other state: the state is used
    torch.testing.assert_close(alone, first[1:])  # batch items do not mix


@pytest.mark.parametrize("name", METHODS)
def test_padding_is_cropped_back_in_place(models, name):
    """An impulse in the input changes the output where it is: the centred pad and crop line up."""
    blank = torch.zeros(1, 5, 45, 61)
    impulse = blank.clone()
    impulse[0, :, 7, 50] = 3.0
    with torch.no_grad():
        change = (models[name](impulse)[0] - models[name](blank)[0]).abs()[0, 0]
    row, col = divmod(int(change.argmax()), 61)
    assert abs(row - 7) <= 2 and abs(col - 50) <= 2


def test_voxel_grid_of_the_wrong_shape_is_one_line(models):
    with pytest.raises(
        EinexusError, match=r"firenet: expected a voxel grid \[B, 5, H, W\], got \[1, 3, 8, 8\]"
    ):
        models["firenet"](torch.zeros(1, 3, 8, 8))
    with pytest.raises(EinexusError, match="unknown reconstruction method 'e2vid'"):
        build_reconstructor("e2vid")


def test_fourier_bessel_bases_are_unit_and_independent():
    bases = fourier_bessel_bases(5, 6).numpy()
    assert bases.shape == (12, 25)
    np.testing.assert_allclose(np.linalg.norm(bases, axis=1), 1.0, rtol=1e-5)
    assert np.linalg.matrix_rank(bases) == 12
    small = bases[:6].reshape(6, 5, 5)
    assert np.abs(small[:, [0, -1]]).max() == 0 and np.abs(small[:, :, [0, -1]]).max() == 0  # 3x3, padded


def test_official_firenet_loads_strictly_with_its_config():
    path = shared_file("weights/firenet/model.pth")
    released = torch.load(path, map_location="cpu", weights_only=True)
    config = released["config"]["model"]
    assert (config["num_bins"], config["base_num_channels"], config["kernel_size"]) == (5, 16, 3)
    assert (config["final_activation"], config["recurrent_block_type"]) == ("none", "convgru")
    model, source = load_reconstructor("firenet", path)
    assert source == "official (EVREAL FireNet, sha256 a64af319)" == model.weights_source
    ours = model.state_dict()
    assert list(ours) == list(released["state_dict"])  # the same names, in the same order
    for key, value in released["state_dict"].items():
        assert torch.equal(ours[key], value)
    assert not model.training and not any(p.requires_grad for p in model.parameters())


def test_wrong_layout_or_unreadable_file_is_one_line_naming_it(tmp_path, models):
    wrong = tmp_path / "e2vid_as_firenet.pth"
    torch.save({"state_dict": models["e2vid_plus"].state_dict()}, wrong)
    with pytest.raises(DataError) as info:
        load_reconstructor("firenet", wrong)
    message = str(info.value)
    assert message.startswith(str(wrong)) and "\n" not in message
    assert "does not match the official FireNet layout: unexpected key 'unetrecurrent." in message
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="garbage.pth: not a readable PyTorch checkpoint") as info:
        load_reconstructor("e2vid_plus", garbage)
    assert "\n" not in str(info.value)


def test_trained_here_file_round_trips_and_refuses_another_method(tmp_path, models):
    path = tmp_path / "hyper.pt"
    save_reconstructor(path, models["hypere2vid"], "trained here (test, 0 steps)")
    model, source = load_reconstructor("hypere2vid", path)
    assert source == "trained here (test, 0 steps)"
    voxel = torch.randn(1, 5, 40, 56)
    with torch.no_grad():
        assert torch.equal(model(voxel)[0], models["hypere2vid"](voxel)[0])
    with pytest.raises(DataError, match="hyper.pt: holds a hypere2vid reconstructor, not e2vid"):
        load_reconstructor("e2vid_plus", path)


def test_official_layout_with_module_prefix_loads_and_is_labelled_by_its_file(tmp_path, models):
    path = tmp_path / "e2vid_plus.pth"
    state = {f"module.{k}": v for k, v in models["e2vid_plus"].state_dict().items()}
    torch.save({"state_dict": state, "epoch": 3}, path)
    model, source = load_reconstructor("e2vid_plus", path)
    assert source.startswith("file e2vid_plus.pth (sha256 ")
    assert model.unetrecurrent.final_activation == "none"  # Stoffregen's template: no final activation
    for key, value in models["e2vid_plus"].state_dict().items():
        assert torch.equal(model.state_dict()[key], value)
