"""Image extractors E_I (SuperPoint, SiLK): output contract, and strict loading of the official key layouts.

No official weights are available offline, so the checkpoints here are fakes: random tensors under exactly
the published key names and shapes (written out below from the official sources, independently of the
modules under test), saved the way the releases are saved.
"""

from __future__ import annotations

import argparse
from collections import OrderedDict

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from einexus.errors import EinexusError
from einexus.models.checkpoints import OUTPUT_KEYS, ImageExtractor, count_parameters
from einexus.models.silk import SiLK, load_silk
from einexus.models.superpoint import SuperPoint, load_superpoint

# magicleap/SuperPointPretrainedNetwork demo_superpoint.py (SuperPointNet);
# identical in cvg/LightGlue lightglue/superpoint.py (SuperPoint)
MAGIC_LEAP_CONVS = {
    "conv1a": (64, 1, 3, 3),
    "conv1b": (64, 64, 3, 3),
    "conv2a": (64, 64, 3, 3),
    "conv2b": (64, 64, 3, 3),
    "conv3a": (128, 64, 3, 3),
    "conv3b": (128, 128, 3, 3),
    "conv4a": (128, 128, 3, 3),
    "conv4b": (128, 128, 3, 3),
    "convPa": (256, 128, 3, 3),
    "convPb": (65, 256, 1, 1),
    "convDa": (256, 128, 3, 3),
    "convDb": (256, 256, 1, 1),
}
SILK_PREFIX = "_mods.model."


def fake_magic_leap_state_dict(seed: int = 0) -> OrderedDict:
    gen = torch.Generator().manual_seed(seed)
    state = OrderedDict()
    for name, shape in MAGIC_LEAP_CONVS.items():
        fan_in = shape[1] * shape[2] * shape[3]
        state[f"{name}.weight"] = torch.randn(shape, generator=gen) * (2.0 / fan_in) ** 0.5
        state[f"{name}.bias"] = torch.randn(shape[0], generator=gen) * 0.01
    return state


def fake_silk_state_dict(prefix: str = SILK_PREFIX, seed: int = 0) -> OrderedDict:
    """SiLKVGG with ParametricVGG(channels=(64, 64, 128, 128), BatchNorm per stage) as in pvgg-4.ckpt."""
    gen = torch.Generator().manual_seed(seed)
    state = OrderedDict()

    def conv(key: str, c_out: int, c_in: int, k: int) -> None:
        state[f"{key}.weight"] = torch.randn(c_out, c_in, k, k, generator=gen) * (2.0 / (c_in * k * k)) ** 0.5
        state[f"{key}.bias"] = torch.randn(c_out, generator=gen) * 0.01

    def batch_norm(key: str, c: int) -> None:
        state[f"{key}.weight"] = 1.0 + 0.1 * torch.randn(c, generator=gen)
        state[f"{key}.bias"] = 0.1 * torch.randn(c, generator=gen)
        state[f"{key}.running_mean"] = 0.1 * torch.randn(c, generator=gen)
        state[f"{key}.running_var"] = 0.5 + torch.rand(c, generator=gen)
        state[f"{key}.num_batches_tracked"] = torch.tensor(1000)

    state[f"{prefix}descriptor_scale_factor"] = torch.tensor(1.41)
    c_in = 1
    for stage, c_out in enumerate((64, 64, 128, 128)):
        for block in (0, 1):
            base = f"{prefix}backbone._backbone.layers.{stage}.{block}"
            conv(f"{base}.0", c_out, c_in if block == 0 else c_out, 3)
            batch_norm(f"{base}.2", c_out)
        c_in = c_out
    for head, short, out in (("logits", "det", 1), ("raw_descriptors", "des", 128)):
        base = f"{prefix}backbone._heads._mods.{head}._{short}H"
        conv(f"{base}1.0", 128, 128, 3)
        batch_norm(f"{base}1.2", 128)
        conv(f"{base}2.0", out, 128, 1)
        batch_norm(f"{base}2.1", out)
    return state


def lightning_checkpoint(state_dict: dict, **extra) -> dict:
    return {
        "epoch": 9,
        "global_step": 70339,
        "pytorch-lightning_version": "1.5.10",
        "state_dict": state_dict,
        **extra,
    }


def image(height: int, width: int, batch: int = 1, seed: int = 0) -> torch.Tensor:
    return torch.rand(batch, 1, height, width, generator=torch.Generator().manual_seed(seed))


def assert_one_line_error(excinfo, *needles: str) -> None:
    message = str(excinfo.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


@pytest.fixture(scope="module")
def superpoint() -> SuperPoint:
    torch.manual_seed(0)
    return SuperPoint().eval()


@pytest.fixture(scope="module")
def silk() -> SiLK:
    return load_silk(fake_silk_state_dict())


# --- common interface -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "dim", "stride", "name"), [(SuperPoint, 256, 8, "superpoint"), (SiLK, 128, 1, "silk")]
)
def test_common_interface_attributes(cls, dim, stride, name):
    assert issubclass(cls, ImageExtractor)
    assert (cls.descriptor_dim, cls.stride, cls.name) == (dim, stride, name)
    assert cls().weights_source == "random-init"


@pytest.mark.parametrize("cls", [SuperPoint, SiLK])
def test_rejects_non_grey_images(cls):
    with pytest.raises(EinexusError) as excinfo:
        cls()(torch.rand(1, 3, 64, 80))
    assert_one_line_error(excinfo, "[B, 1, H, W]", "[1, 3, 64, 80]")


# --- SuperPoint ---------------------------------------------------------------------------------------


def test_superpoint_output_shapes_and_ranges(superpoint):
    with torch.no_grad():
        out = superpoint(image(64, 80, batch=2))
    assert set(out) == set(OUTPUT_KEYS)
    assert out["features"].shape == (2, 128, 8, 10)
    assert out["score_logits"].shape == (2, 65, 8, 10)
    assert out["scores"].shape == (2, 1, 64, 80)
    assert out["descriptors"].shape == (2, 256, 8, 10)
    assert out["features"].min() >= 0  # after ReLU
    assert 0 <= out["scores"].min() and out["scores"].max() <= 1
    torch.testing.assert_close(out["descriptors"].norm(dim=1), torch.ones(2, 8, 10))


def test_superpoint_scores_are_cell_softmax_without_dustbin(superpoint):
    with torch.no_grad():
        out = superpoint(image(64, 80))
    probabilities = F.softmax(out["score_logits"], dim=1)
    torch.testing.assert_close(probabilities.sum(dim=1), torch.ones(1, 8, 10))
    cell_sums = F.pixel_unshuffle(out["scores"], 8).sum(dim=1)  # the 64 non-dustbin probabilities per cell
    torch.testing.assert_close(cell_sums, 1 - probabilities[:, 64])
    assert cell_sums.max() <= 1 + 1e-6

    # pixel layout as in the Magic Leap demo: (Hc, Wc, 64) -> (Hc, Wc, 8, 8) -> (Hc, 8, Wc, 8)
    nodust = probabilities[0, :64].numpy().transpose(1, 2, 0)
    heatmap = nodust.reshape(8, 10, 8, 8).transpose(0, 2, 1, 3).reshape(64, 80)
    np.testing.assert_allclose(out["scores"][0, 0].numpy(), heatmap, rtol=0, atol=1e-7)


def test_superpoint_handles_sizes_not_divisible_by_8(superpoint):
    with torch.no_grad():
        out = superpoint(image(60, 90))
        padded = superpoint(F.pad(image(60, 90), (0, 6, 0, 4), mode="replicate"))
    assert out["scores"].shape == (1, 1, 60, 90)
    assert out["features"].shape == (1, 128, 8, 12)
    assert out["descriptors"].shape == (1, 256, 8, 12)
    assert out["score_logits"].shape == (1, 65, 8, 12)
    torch.testing.assert_close(out["scores"], padded["scores"][..., :60, :90])
    torch.testing.assert_close(out["descriptors"], padded["descriptors"])


def test_superpoint_parameter_count_matches_architecture():
    expected = sum(np.prod(shape) + shape[0] for shape in MAGIC_LEAP_CONVS.values())
    assert count_parameters(SuperPoint()) == expected == 1_300_865  # "about 1.3M"


def test_superpoint_module_names_are_the_magic_leap_keys():
    model = SuperPoint()
    fake = fake_magic_leap_state_dict()
    assert list(model.state_dict()) == list(fake)
    model.load_state_dict(fake, strict=True)


def test_fake_magic_leap_checkpoint_loads_strictly_with_identical_outputs(tmp_path):
    source = SuperPoint().eval()
    source.load_state_dict(fake_magic_leap_state_dict(seed=3), strict=True)
    path = tmp_path / "superpoint_v1.pth"
    torch.save(source.state_dict(), path)  # the Magic Leap / LightGlue release is a bare state dict

    loaded = load_superpoint(path)
    assert loaded.weights_source == "official:superpoint_v1.pth"
    assert not loaded.training and not any(p.requires_grad for p in loaded.parameters())
    x = image(64, 80, seed=5)
    with torch.no_grad():
        expected, got = source(x), loaded(x)
    for key in OUTPUT_KEYS:
        assert torch.equal(expected[key], got[key]), key


def test_superpoint_loader_unwraps_dataparallel_and_state_dict_wrappers(tmp_path):
    fake = fake_magic_leap_state_dict(seed=1)
    path = tmp_path / "wrapped.pth"
    torch.save({"state_dict": {f"module.{k}": v for k, v in fake.items()}}, path)
    loaded = load_superpoint(path, freeze=False)
    assert loaded.training
    assert torch.equal(loaded.convDb.weight, fake["convDb.weight"])
    assert load_superpoint(fake).weights_source == "state-dict:magicleap"
    assert load_superpoint(fake, weights_source="random-init").weights_source == "random-init"


def test_superpoint_missing_key_is_one_line_naming_file_and_key(tmp_path):
    fake = fake_magic_leap_state_dict()
    del fake["convPb.bias"]
    path = tmp_path / "superpoint_v1.pth"
    torch.save(fake, path)
    with pytest.raises(EinexusError) as excinfo:
        load_superpoint(path)
    assert_one_line_error(excinfo, str(path), "missing key 'convPb.bias'")


def test_superpoint_extra_key_is_one_line_naming_file_and_key(tmp_path):
    fake = fake_magic_leap_state_dict()
    fake["convPc.weight"] = torch.zeros(3)
    path = tmp_path / "superpoint_v1.pth"
    torch.save(fake, path)
    with pytest.raises(EinexusError) as excinfo:
        load_superpoint(path)
    assert_one_line_error(excinfo, str(path), "unexpected key 'convPc.weight'")


def test_superpoint_shape_mismatch_and_unknown_layout_are_one_line():
    fake = fake_magic_leap_state_dict()
    fake["convDb.weight"] = torch.zeros(128, 256, 1, 1)
    with pytest.raises(EinexusError) as excinfo:
        load_superpoint(fake)
    assert_one_line_error(excinfo, "<state dict>", "'convDb.weight'", "[128, 256, 1, 1]", "[256, 256, 1, 1]")
    with pytest.raises(EinexusError) as excinfo:
        load_superpoint(fake_silk_state_dict())
    assert_one_line_error(excinfo, "unexpected key '_mods.model.descriptor_scale_factor'", "missing key")


def test_unreadable_checkpoint_files_are_one_line(tmp_path):
    with pytest.raises(EinexusError) as excinfo:
        load_superpoint(tmp_path / "absent.pth")
    assert_one_line_error(excinfo, "absent.pth", "not found")
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a torch file\n" * 10)
    with pytest.raises(EinexusError) as excinfo:
        load_superpoint(garbage)
    assert_one_line_error(excinfo, "garbage.pth", "not a readable PyTorch checkpoint")


# --- SiLK ---------------------------------------------------------------------------------------------


def test_silk_output_shapes_and_ranges(silk):
    with torch.no_grad():
        out = silk(image(64, 80))
    assert set(out) == set(OUTPUT_KEYS)
    assert out["features"].shape == (1, 128, 64, 80)
    assert out["score_logits"].shape == (1, 1, 64, 80)
    assert out["scores"].shape == (1, 1, 64, 80)
    assert out["descriptors"].shape == (1, 128, 64, 80)
    assert 0 <= out["scores"].min() and out["scores"].max() <= 1
    torch.testing.assert_close(out["scores"], torch.sigmoid(out["score_logits"]))
    torch.testing.assert_close(out["descriptors"].norm(dim=1), torch.ones(1, 64, 80))
    assert out["features"].min() < 0 < out["features"].max()  # BatchNorm comes after the ReLU


def test_silk_interior_matches_the_official_unpadded_model(silk):
    unpadded = load_silk(fake_silk_state_dict(), input_padding=None)
    x = image(48, 56, seed=2)
    with torch.no_grad():
        full, official = silk(x), unpadded(x)
    assert official["scores"].shape == (1, 1, 48 - 18, 56 - 18)  # 9 px lost per side
    for key in OUTPUT_KEYS:
        torch.testing.assert_close(full[key][..., 9:-9, 9:-9], official[key], rtol=1e-4, atol=1e-5)


def test_silk_rejects_images_too_small_for_reflect_padding(silk):
    with pytest.raises(EinexusError) as excinfo:
        silk(image(8, 40))
    assert_one_line_error(excinfo, "silk", "8x40")


def test_silk_parameter_count_matches_architecture(silk):
    conv = lambda c_out, c_in, k: c_out * c_in * k * k + c_out  # noqa: E731
    backbone = sum(
        conv(o, i, 3) + conv(o, o, 3) + 4 * o for i, o in ((1, 64), (64, 64), (64, 128), (128, 128))
    )
    detector = conv(128, 128, 3) + 2 * 128 + conv(1, 128, 1) + 2 * 1
    descriptor = conv(128, 128, 3) + 2 * 128 + conv(128, 128, 1) + 2 * 128
    assert count_parameters(SiLK()) == backbone + detector + descriptor == 942_147
    assert count_parameters(silk) == 942_147 and count_parameters(silk, trainable_only=True) == 0


def test_fake_silk_lightning_checkpoint_loads(tmp_path):
    fake = fake_silk_state_dict(seed=4)
    path = tmp_path / "pvgg-4.ckpt"
    torch.save(lightning_checkpoint(fake), path)
    model = load_silk(path)
    assert model.weights_source == "official:pvgg-4.ckpt"
    assert not model.training
    pairs = {
        "backbone.layers.3.1.0.weight": "backbone._backbone.layers.3.1.0.weight",
        "backbone.layers.0.0.2.running_var": "backbone._backbone.layers.0.0.2.running_var",
        "detector_head.block2.0.weight": "backbone._heads._mods.logits._detH2.0.weight",
        "detector_head.block2.1.running_mean": "backbone._heads._mods.logits._detH2.1.running_mean",
        "descriptor_head.block1.2.bias": "backbone._heads._mods.raw_descriptors._desH1.2.bias",
        "descriptor_scale_factor": "descriptor_scale_factor",
    }
    state = model.state_dict()
    for ours, official in pairs.items():
        assert torch.equal(state[ours], fake[SILK_PREFIX + official]), ours
    assert len(state) == len(fake)

    # the same weights as a SiLKVGG state dict (the official loader's stripped keys) give the same outputs
    stripped = {k[len(SILK_PREFIX) :]: v for k, v in fake.items()}
    again = load_silk(stripped)
    assert again.weights_source == "state-dict:silk-vgg"
    x = image(40, 44, seed=6)
    with torch.no_grad():
        a, b = model(x), again(x)
    for key in OUTPUT_KEYS:
        assert torch.equal(a[key], b[key]), key
    # and this module's own state dict round-trips
    assert load_silk(model.state_dict()).weights_source == "state-dict:einexus-silk"


def test_silk_missing_key_is_one_line_naming_the_official_key(tmp_path):
    fake = fake_silk_state_dict()
    missing = "_mods.model.backbone._heads._mods.raw_descriptors._desH2.1.running_var"
    del fake[missing]
    path = tmp_path / "pvgg-4.ckpt"
    torch.save(lightning_checkpoint(fake), path)
    with pytest.raises(EinexusError) as excinfo:
        load_silk(path)
    assert_one_line_error(excinfo, str(path), f"missing key '{missing}'")


def test_silk_extra_key_is_one_line_naming_the_key(tmp_path):
    fake = fake_silk_state_dict()
    fake["_mods.ghost_similarity.ghost_sim"] = torch.tensor(0.5)
    path = tmp_path / "pvgg-4.ckpt"
    torch.save(lightning_checkpoint(fake), path)
    with pytest.raises(EinexusError) as excinfo:
        load_silk(path)
    assert_one_line_error(excinfo, str(path), "unexpected key '_mods.ghost_similarity.ghost_sim'")
    fake.pop("_mods.ghost_similarity.ghost_sim")
    fake["_mods.model.backbone._heads._mods.extra.weight"] = torch.zeros(1)
    with pytest.raises(EinexusError) as excinfo:
        load_silk(fake)
    assert_one_line_error(excinfo, "unexpected key '_mods.model.backbone._heads._mods.extra.weight'")
    fake.pop("_mods.model.backbone._heads._mods.extra.weight")
    fake["_mods.model.backbone._backbone.layers.4.0.0.weight"] = torch.zeros(1)  # a fifth stage
    with pytest.raises(EinexusError) as excinfo:
        load_silk(fake)
    assert_one_line_error(excinfo, "unexpected key '_mods.model.backbone._backbone.layers.4.0.0.weight'")


def test_checkpoint_with_pickled_objects_needs_trusted(tmp_path):
    path = tmp_path / "pvgg-4.ckpt"
    torch.save(
        lightning_checkpoint(fake_silk_state_dict(), hyper_parameters=argparse.Namespace(lr=1e-4)), path
    )
    with pytest.raises(EinexusError) as excinfo:
        load_silk(path)
    assert_one_line_error(excinfo, str(path), "trusted=True")
    assert load_silk(path, trusted=True).weights_source == "official:pvgg-4.ckpt"
