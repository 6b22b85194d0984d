"""SiLK (Gleize et al., ICCV 2023) with the VGG-4 backbone of ``pvgg-4.ckpt`` as an image extractor E_I.

Architecture, from facebookresearch/silk ``etc/backbones/silk-pvgg-4.yaml`` (+ ``silk-pvgg-defaults.yaml``,
``silk-vgg.yaml``), ``lib/backbones/superpoint/vgg.py`` (``ParametricVGG``), ``lib/backbones/silk/silk.py``
(``SiLKVGG``), ``lib/backbones/superpoint/magicpoint.py`` (``DetectorHead``) and
``lib/backbones/superpoint/superpoint.py`` (``DescriptorHead``):

- backbone ``ParametricVGG(channels=(64, 64, 128, 128), use_max_pooling=False, padding=0)`` with a
  ``BatchNorm2d(affine=True)`` per stage: 4 stages of *two* blocks each (8 convolutions), every block being
  Conv3x3 -> ReLU -> BatchNorm (note the order: BN after ReLU), no pooling, so the map stays at full
  resolution; output 128 channels;
- detector head: Conv3x3(128 -> 128) -> ReLU -> BN, then Conv1x1(128 -> 1) -> BN: one logit per pixel,
  ``scores = sigmoid(logits)``;
- descriptor head: Conv3x3(128 -> 128) -> ReLU -> BN, then Conv1x1(128 -> 128) -> BN; descriptors are the
  L2-normalised raw output. The official model multiplies them by ``descriptor_scale_factor`` (1.41, kept
  here as a buffer of that name, loaded from the checkpoint) before matching; ``descriptors`` here are unit
  norm, multiply by ``model.descriptor_scale_factor`` to get SiLK's ``normalized_descriptors``.

942,147 parameters (BatchNorm running statistics and the scale factor are buffers, not counted).

Border: the official model uses ``padding=0`` everywhere, so its 9 stacked 3x3 convolutions (8 in the
backbone, 1 per head) shrink the output by 9 pixels on each side: output pixel (i, j) belongs to image
pixel (i + 9, j + 9). The distillation losses compare full-resolution maps, so here the *input* is padded by
9 pixels (``input_padding``, default ``"reflect"``) and the convolutions keep the official ``padding=0``.
That gives ``[B, *, H, W]`` outputs aligned with the image, and every pixel at least 9 px from the border
gets exactly the value the official model computes there (the released weights never saw zero-padded
activations, which padding each convolution would introduce at every layer). ``features`` is the backbone
output cropped by the head's 1-pixel margin so it is aligned too. ``input_padding=None`` reproduces the
official unpadded model (outputs ``(H - 18) x (W - 18)``), for parity checks.

Checkpoint layouts accepted by ``load_silk`` (a local path or a state dict; no download here):

- the released PyTorch Lightning checkpoint (``pvgg-4.ckpt``): the tensors live under ``"state_dict"`` with
  keys prefixed ``_mods.model.`` -- the Lightning module ``SiLKBase`` (``lib/models/silk.py``) keeps the
  network in a ``MixedModuleDict`` under ``"model"`` (``MixedModuleDict`` stores modules in ``_mods``) and
  redirects ``state_dict()`` to it; the official loader (``scripts/examples/common.py``) strips
  ``len("_mods.model.")`` characters from *every* key and loads strictly, so no other keys occur. Inside,
  ``SiLKVGG`` names ``backbone`` a ``SharedBackboneMultipleHeads`` whose network is ``_backbone`` and whose
  heads sit in another ``MixedModuleDict`` ``_heads`` under ``"logits"`` and ``"raw_descriptors"``:

  ``_mods.model.descriptor_scale_factor``  (0-d tensor)
  ``_mods.model.backbone._backbone.layers.{0..3}.{0,1}.0.*``  (conv: weight, bias)
  ``_mods.model.backbone._backbone.layers.{0..3}.{0,1}.2.*``  (BatchNorm)
  ``_mods.model.backbone._heads._mods.logits._detH1.{0,2}.*`` and ``._detH2.{0,1}.*``
  ``_mods.model.backbone._heads._mods.raw_descriptors._desH1.{0,2}.*`` and ``._desH2.{0,1}.*``

  where a BatchNorm ``*`` is ``weight, bias, running_mean, running_var, num_batches_tracked``; 85 keys.

- the same keys without ``_mods.model.`` (a ``SiLKVGG`` state dict, i.e. after the official strip);
- this module's own ``state_dict()`` (``backbone.layers...``, ``detector_head.block{1,2}...``,
  ``descriptor_head.block{1,2}...``, ``descriptor_scale_factor``).

Uncertainty: these key names are derived from the official source code (module attribute names and the
official loader), not read from the released ``pvgg-4.ckpt`` file, which was not available here; one
third-party script that loads SiLK Lightning checkpoints uses the same three prefixes
(``_mods.model.backbone._backbone``, ``..._heads._mods.logits``, ``..._heads._mods.raw_descriptors``). If
the released file also carries a ``_mods.ghost_similarity.ghost_sim`` key (only when trained with
``ghost_similarity`` set; the default config has it null), it is reported as unexpected.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from einexus.errors import EinexusError
from einexus.models.blocks import ConvHead, conv_relu_bn
from einexus.models.checkpoints import (
    CheckpointSource,
    ImageExtractor,
    finish_loading,
    load_strict,
    read_checkpoint,
    source_label,
    unwrap_state_dict,
)

BACKBONE_CHANNELS = (64, 64, 128, 128)
FEATURE_CHANNELS = 128
DESCRIPTOR_SCALE_FACTOR = 1.41
BORDER = 2 * len(BACKBONE_CHANNELS) + 1  # unpadded 3x3 convs: 8 in the backbone + 1 in each head
PAD_MODES = ("reflect", "replicate", "constant")

LIGHTNING_PREFIX = "_mods.model."
# official SiLKVGG key prefix -> this module's key prefix (sub-indices 0/2 and 0/1 are the same on both sides)
OFFICIAL_PREFIXES = {
    "backbone._backbone.": "backbone.",
    "backbone._heads._mods.logits._detH1.": "detector_head.block1.",
    "backbone._heads._mods.logits._detH2.": "detector_head.block2.",
    "backbone._heads._mods.raw_descriptors._desH1.": "descriptor_head.block1.",
    "backbone._heads._mods.raw_descriptors._desH2.": "descriptor_head.block2.",
    "descriptor_scale_factor": "descriptor_scale_factor",
}


class SiLKBackbone(nn.Module):
    """VGG-4 without pooling: ``layers[i]`` = two Conv-ReLU-BN blocks of ``BACKBONE_CHANNELS[i]`` channels."""

    def __init__(self, in_channels: int = 1, channels: tuple[int, ...] = BACKBONE_CHANNELS) -> None:
        super().__init__()
        stages = []
        for c_in, c_out in zip((in_channels,) + channels[:-1], channels, strict=True):
            stages.append(nn.Sequential(conv_relu_bn(c_in, c_out, 0), conv_relu_bn(c_out, c_out, 0)))
        self.layers = nn.ModuleList(stages)

    def forward(self, x: Tensor) -> Tensor:
        for stage in self.layers:
            x = stage(x)
        return x


class SiLK(ImageExtractor):
    """SiLK VGG-4 (``pvgg-4.ckpt`` architecture) with full-resolution outputs via input padding."""

    name = "silk"
    descriptor_dim = 128
    stride = 1

    def __init__(self, input_padding: str | None = "reflect") -> None:
        super().__init__()
        if input_padding is not None and input_padding not in PAD_MODES:
            raise EinexusError(
                f"silk: input_padding must be None or one of {', '.join(PAD_MODES)}, got '{input_padding}'"
            )
        self.input_padding = input_padding
        self.backbone = SiLKBackbone()
        self.detector_head = ConvHead(FEATURE_CHANNELS, FEATURE_CHANNELS, 1, padding=0)
        self.descriptor_head = ConvHead(FEATURE_CHANNELS, FEATURE_CHANNELS, self.descriptor_dim, padding=0)
        self.register_buffer("descriptor_scale_factor", torch.tensor(DESCRIPTOR_SCALE_FACTOR))

    def forward(self, image: Tensor) -> dict[str, Tensor]:
        if self.input_padding is None:
            self.check_image(image, min_size=2 * BORDER + 1)
            x = image
        else:
            # reflect padding needs more pixels than the pad; the others work from 1 pixel
            self.check_image(image, min_size=BORDER + 1 if self.input_padding == "reflect" else 1)
            x = F.pad(image, (BORDER,) * 4, mode=self.input_padding)
        backbone_out = self.backbone(x)
        logits = self.detector_head(backbone_out)
        descriptors = F.normalize(self.descriptor_head(backbone_out), p=2, dim=1)
        features = backbone_out[..., 1:-1, 1:-1]  # the heads' 3x3 conv trims 1 px: align with their outputs
        return {
            "features": features,
            "scores": torch.sigmoid(logits),
            "descriptors": descriptors,
            "score_logits": logits,
        }


def _native_name(key: str, lightning: bool) -> str:
    """This module's name for an official key; a key outside the known prefixes keeps its original name."""
    inner = key
    if lightning:
        if not key.startswith(LIGHTNING_PREFIX):
            return key
        inner = key[len(LIGHTNING_PREFIX) :]
    for src, dst in OFFICIAL_PREFIXES.items():
        if inner.startswith(src):
            return dst + inner[len(src) :]
    return key


def _official_name(key: str, lightning: bool) -> str:
    """The official name of one of this module's keys (for messages); other keys are returned unchanged."""
    for src, dst in OFFICIAL_PREFIXES.items():
        if key.startswith(dst):
            return (LIGHTNING_PREFIX if lightning else "") + src + key[len(dst) :]
    return key


def load_silk(
    source: CheckpointSource,
    *,
    freeze: bool = True,
    trusted: bool = False,
    weights_source: str | None = None,
    input_padding: str | None = "reflect",
) -> SiLK:
    """SiLK with weights from a local checkpoint file or a state dict (layouts: module docstring).

    ``freeze`` (default) puts the model in eval mode with gradients off (BatchNorm uses running statistics).
    ``trusted=True`` allows full unpickling, needed if the Lightning file stores custom objects (e.g.
    hyper-parameters); pass it only for a checksum-verified download.
    Raises ``einexus.errors.DataError`` (an ``EinexusError``) with one line naming the file and the key.
    """
    obj, label = read_checkpoint(source, trusted=trusted)
    state_dict = unwrap_state_dict(obj, label)
    if any(key.startswith(LIGHTNING_PREFIX) for key in state_dict):
        layout, tag, official, lightning = (
            "SiLK Lightning checkpoint (pvgg-4.ckpt)",
            "silk-lightning",
            True,
            True,
        )
    elif any(key.startswith("backbone._backbone.") for key in state_dict):
        layout, tag, official, lightning = "SiLKVGG state dict", "silk-vgg", True, False
    else:
        layout, tag, official, lightning = "einexus SiLK", "einexus-silk", False, False
    if official:
        state_dict = {_native_name(key, lightning): value for key, value in state_dict.items()}
    model = SiLK(input_padding=input_padding)
    load_strict(model, state_dict, label, layout, source_name=lambda key: _official_name(key, lightning))
    return finish_loading(model, weights_source or source_label(source, tag, official=official), freeze)
