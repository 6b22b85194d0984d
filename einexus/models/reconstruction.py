"""Event-to-video reconstruction networks (the paper's E2VID+, HyperE2VID and FireNet baselines).

Every network is a ``Reconstructor``: ``forward(voxel, state) -> (image, state)`` takes a ``[B, 5, H, W]``
voxel grid and the state returned by the previous call (``None`` at the start of a sequence) and returns a
``[B, 1, H, W]`` image in ``[0, 1]``. Inside, the voxel grid is zero-padded, centred, to a multiple of
``pad_multiple`` and the image cropped back, as EVREAL's ``CropParameters`` does; the output is clipped to
``[0, 1]``, as EVREAL clips every method's output before its metrics (and as the networks' own inference
scripts do). ``normalize_voxels`` says whether EVREAL normalises the voxel grid for this method (its
``event_tensor_normalization``); the runner in ``einexus.reconstruct`` applies it.

- ``FireNet`` (Scheerlinck et al., WACV 2020), EVREAL's ``FireNet_legacy`` (``pretrained/FireNet/model.pth``,
  config ``firenet_no_skip``): head conv 3x3 (16) + ConvGRU, residual block + ConvGRU, residual block,
  1x1 prediction conv, no final activation; 37,777 parameters. Its keys (``net.head.conv.conv2d.*``,
  ``net.head.recurrent_block.{reset,update,out}_gate.*``, ``net.resblocks.0.conv.conv{1,2}.*``,
  ``net.resblocks.0.recurrent_block.*``, ``net.resblocks.1.conv{1,2}.*``, ``net.pred.conv2d.*``) are the
  release's. EVREAL pads FireNet's input to a multiple of 16: its ``BaseE2VID`` defaults ``num_encoders`` to
  4 when the config has none, and FireNet's has none; the same padding is used here, so the border pixels
  see what they saw there.
- ``E2VIDPlus``: E2VID's recurrent U-Net as retrained by Stoffregen et al. (ECCV 2020): head conv 5x5 (32),
  three stride-2 conv 5x5 + ConvLSTM encoders (64, 128, 256), two residual blocks, three bilinear-upsample
  conv 5x5 decoders with summed skips, 1x1 prediction conv. Keys ``unetrecurrent.*`` as in EVREAL's and
  Stoffregen's ``E2VIDRecurrent``. Padding to a multiple of 8.
- ``HyperE2VID``: the same U-Net whose first decoder is dynamic (``reconstruction_dynamic``); the state also
  holds the previous reconstruction (detached, as in the authors' code), which guides the decoder.

Final activation of the U-Nets: ``"sigmoid"`` (the default, used for weights trained here) or ``"none"``.
Stoffregen's training template (``config/reconstruction.json``, which HyperE2VID's code follows) sets no
final activation and its inference clips the output; ``load_reconstructor`` therefore builds official-layout
U-Net files with ``"none"``. Those releases pickle a ``parse_config.ConfigParser``, which a weights-only load
refuses: re-save their ``state_dict`` as a plain dict first.

Weight files (``load_reconstructor``): an einexus file ``{"format": "einexus-reconstructor", "method",
"final_activation", "model", "weights_source"}`` written by ``save_reconstructor`` (weights trained here), or
an official state dict (flat, or under ``"state_dict"``, ``module.`` prefixes allowed). Anything else is one
``DataError`` line naming the file.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from einexus.errors import DataError, EinexusError
from einexus.io import atomic_path
from einexus.models.bundled_weights import file_sha256
from einexus.models.checkpoints import load_strict, read_checkpoint, strip_common_prefix, unwrap_state_dict
from einexus.models.reconstruction_blocks import (
    ConvGRU,
    ConvLayer,
    ConvLSTM,
    RecurrentLayer,
    ResidualBlock,
    UpsampleConvLayer,
)
from einexus.models.reconstruction_dynamic import DynamicUpsampleLayer
from einexus.names import BASELINE_DISPLAY_NAMES

NUM_BINS = 5
FINAL_ACTIVATIONS = ("sigmoid", "none")
FILE_FORMAT = "einexus-reconstructor"
# sha256 of released files whose layout this module loads, and their labels
OFFICIAL_FILES = {
    "a64af3191a00e9f01cd47d086d9a88c35ff1e63756566ca44b4ff02301ca696e": ("firenet", "EVREAL FireNet"),
}

State = tuple


class Reconstructor(nn.Module):
    """Common interface (module docstring); subclasses set the class attributes and implement ``step``."""

    name: str = "reconstructor"
    display_name: str = "Reconstructor"
    pad_multiple: int = 1
    normalize_voxels: bool = False
    num_bins: int = NUM_BINS

    def __init__(self) -> None:
        super().__init__()
        self.weights_source = "random-init"

    def step(self, voxel: Tensor, state: State | None) -> tuple[Tensor, State]:  # pragma: no cover - abstract
        raise NotImplementedError

    def forward(self, voxel: Tensor, state: State | None = None) -> tuple[Tensor, State]:
        if not isinstance(voxel, Tensor) or voxel.dim() != 4 or voxel.shape[1] != self.num_bins:
            shape = list(voxel.shape) if isinstance(voxel, Tensor) else type(voxel).__name__
            raise EinexusError(f"{self.name}: expected a voxel grid [B, {self.num_bins}, H, W], got {shape}")
        h, w = voxel.shape[-2:]
        pad_h, pad_w = (-h) % self.pad_multiple, (-w) % self.pad_multiple
        top, left = math.ceil(pad_h / 2), math.ceil(pad_w / 2)
        padded = F.pad(voxel, (left, pad_w - left, top, pad_h - top)) if pad_h or pad_w else voxel
        image, state = self.step(padded, state)
        return image[..., top : top + h, left : left + w].clamp(0.0, 1.0), state


class FireNetCore(nn.Module):
    """EVREAL's ``UNetFire`` with FireNet's config: the ``net`` of the released state dict."""

    def __init__(self, num_bins: int, channels: int = 16, kernel_size: int = 3) -> None:
        super().__init__()
        self.head = RecurrentLayer(ConvLayer(num_bins, channels, kernel_size), ConvGRU(channels))
        self.resblocks = nn.ModuleList(
            [RecurrentLayer(ResidualBlock(channels), ConvGRU(channels)), ResidualBlock(channels)]
        )
        self.pred = ConvLayer(channels, 1, 1, relu=False)
        nn.init.constant_(self.pred.conv2d.bias, 0.5)  # start at mid-grey, as the release's training did

    def forward(self, x: Tensor, state: State | None) -> tuple[Tensor, State]:
        h0, h1 = state if state is not None else (None, None)
        x, h0 = self.head(x, h0)
        x, h1 = self.resblocks[0](x, h1)
        return self.pred(self.resblocks[1](x)), (h0, h1)


class FireNet(Reconstructor):
    """FireNet (module docstring); the official weights are EVREAL's file."""

    name = "firenet"
    display_name = BASELINE_DISPLAY_NAMES["firenet"]
    pad_multiple = 16
    normalize_voxels = True

    def __init__(self) -> None:
        super().__init__()
        self.net = FireNetCore(self.num_bins)

    def step(self, voxel: Tensor, state: State | None) -> tuple[Tensor, State]:
        return self.net(voxel, state)


class RecurrentUNet(nn.Module):
    """E2VID's recurrent U-Net (``unetrecurrent``); ``dynamic`` makes the first decoder HyperE2VID's."""

    def __init__(
        self,
        num_bins: int,
        final_activation: str,
        dynamic: bool = False,
        base: int = 32,
        num_encoders: int = 3,
        kernel_size: int = 5,
        residual_blocks: int = 2,
    ) -> None:
        super().__init__()
        if final_activation not in FINAL_ACTIVATIONS:
            raise EinexusError(
                f"final_activation must be one of {', '.join(FINAL_ACTIVATIONS)}, got {final_activation!r}"
            )
        self.final_activation = final_activation
        widths = [base * 2**i for i in range(num_encoders + 1)]
        self.head = ConvLayer(num_bins, base, kernel_size)
        self.encoders = nn.ModuleList(
            RecurrentLayer(ConvLayer(c, 2 * c, kernel_size, stride=2), ConvLSTM(2 * c, 2 * c))
            for c in widths[:-1]
        )
        self.resblocks = nn.ModuleList(ResidualBlock(widths[-1]) for _ in range(residual_blocks))
        decoders: list[nn.Module] = []
        for i, c in enumerate(reversed(widths[1:])):
            if i == 0 and dynamic:
                decoders.append(DynamicUpsampleLayer(c, c // 2, kernel_size, num_bins))
            else:
                decoders.append(UpsampleConvLayer(c, c // 2, kernel_size))
        self.decoders = nn.ModuleList(decoders)
        self.pred = ConvLayer(base, 1, 1, relu=False)

    def forward(self, voxel: Tensor, states: list, previous: Tensor | None = None) -> tuple[Tensor, list]:
        x = head = self.head(voxel)
        skips, new_states = [], []
        for encoder, state in zip(self.encoders, states, strict=True):
            x, state = encoder(x, state)
            skips.append(x)
            new_states.append(state)
        for block in self.resblocks:
            x = block(x)
        for decoder, skip in zip(self.decoders, reversed(skips), strict=True):
            if isinstance(decoder, DynamicUpsampleLayer):
                x = decoder(x + skip, voxel, previous)
            else:
                x = decoder(x + skip)
        image = self.pred(x + head)
        return (torch.sigmoid(image) if self.final_activation == "sigmoid" else image), new_states


class E2VIDPlus(Reconstructor):
    """E2VID+ (module docstring)."""

    name = "e2vid_plus"
    display_name = BASELINE_DISPLAY_NAMES["e2vid_plus"]
    pad_multiple = 8

    def __init__(self, final_activation: str = "sigmoid") -> None:
        super().__init__()
        self.unetrecurrent = RecurrentUNet(self.num_bins, final_activation)

    def step(self, voxel: Tensor, state: State | None) -> tuple[Tensor, State]:
        states = list(state) if state is not None else [None] * len(self.unetrecurrent.encoders)
        image, states = self.unetrecurrent(voxel, states)
        return image, tuple(states)


class HyperE2VID(Reconstructor):
    """HyperE2VID (module docstring); the state is ``(encoder states, previous image)``."""

    name = "hypere2vid"
    display_name = BASELINE_DISPLAY_NAMES["hypere2vid"]
    pad_multiple = 8

    def __init__(self, final_activation: str = "sigmoid") -> None:
        super().__init__()
        self.unetrecurrent = RecurrentUNet(self.num_bins, final_activation, dynamic=True)

    def step(self, voxel: Tensor, state: State | None) -> tuple[Tensor, State]:
        if state is None:
            states, previous = [None] * len(self.unetrecurrent.encoders), voxel.new_zeros(voxel[:, :1].shape)
        else:
            states, previous = list(state[0]), state[1]
        image, states = self.unetrecurrent(voxel, states, previous)
        return image, (tuple(states), image.detach())


RECONSTRUCTION_METHODS: dict[str, type[Reconstructor]] = {
    "firenet": FireNet,
    "e2vid_plus": E2VIDPlus,
    "hypere2vid": HyperE2VID,
}


def check_method(name: str) -> type[Reconstructor]:
    """The class of method ``name``, or a one-line EinexusError listing the known methods."""
    cls = RECONSTRUCTION_METHODS.get(name)
    if cls is None:
        raise EinexusError(
            f"unknown reconstruction method {name!r}; expected one of {', '.join(RECONSTRUCTION_METHODS)}"
        )
    return cls


def build_reconstructor(name: str, final_activation: str | None = None) -> Reconstructor:
    """A randomly initialised network; ``final_activation`` applies to the U-Nets only (module docstring)."""
    cls = check_method(name)
    if final_activation is None or cls is FireNet:
        return cls()
    return cls(final_activation=final_activation)


def final_activation_of(model: Reconstructor) -> str:
    """``"sigmoid"`` or ``"none"``: what ``build_reconstructor`` needs to rebuild ``model``."""
    unet = getattr(model, "unetrecurrent", None)
    return unet.final_activation if unet is not None else "none"


def save_reconstructor(path: str | Path, model: Reconstructor, weights_source: str) -> None:
    """Write ``model`` as an einexus reconstructor file, atomically, labelled ``weights_source``."""
    payload = {
        "format": FILE_FORMAT,
        "method": model.name,
        "final_activation": final_activation_of(model),
        "model": model.state_dict(),
        "weights_source": weights_source,
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_reconstructor(name: str, weights_path: str | Path) -> tuple[Reconstructor, str]:
    """The network with the weights of ``weights_path`` (eval mode, no gradients) and their source label.

    Labels: the einexus file's own ``weights_source`` (e.g. ``"trained here (...)"``), ``"official (EVREAL
    FireNet, sha256 a64af319)"`` for a known release, else ``"file <name> (sha256 ...)"``.
    """
    check_method(name)
    obj, label = read_checkpoint(weights_path)
    if isinstance(obj, dict) and obj.get("format") == FILE_FORMAT:
        for key in ("method", "final_activation", "model", "weights_source"):
            if key not in obj:
                raise DataError(label, f"reconstructor file lacks key '{key}'")
        if obj["method"] != name:
            raise DataError(label, f"holds a {obj['method']} reconstructor, not {name}")
        if obj["final_activation"] not in FINAL_ACTIVATIONS:
            raise DataError(label, f"unknown final_activation {obj['final_activation']!r}")
        model = build_reconstructor(name, obj["final_activation"])
        load_strict(model, unwrap_state_dict(obj["model"], label), label, f"einexus {model.display_name}")
        source = str(obj["weights_source"])
    else:
        model = build_reconstructor(name, "none")
        state = strip_common_prefix(unwrap_state_dict(obj, label), "module.")
        load_strict(model, state, label, f"the official {model.display_name}")
        sha = file_sha256(weights_path)
        known = OFFICIAL_FILES.get(sha)
        if known is not None and known[0] == name:
            source = f"official ({known[1]}, sha256 {sha[:8]})"
        else:
            source = f"file {Path(weights_path).name} (sha256 {sha[:8]})"
    model.weights_source = source
    model.eval()
    model.requires_grad_(False)
    return model, source
