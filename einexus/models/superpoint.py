"""SuperPoint (DeTone et al., CVPRW 2018) as an image extractor E_I, and its checkpoint loader.

Architecture (Magic Leap release, no BatchNorm): a shared VGG-style encoder of 3x3 convolutions with ReLU,
conv1a/conv1b (64) - maxpool - conv2a/conv2b (64) - maxpool - conv3a/conv3b (128) - maxpool -
conv4a/conv4b (128), then a detector head convPa (256, 3x3, ReLU) + convPb (65, 1x1) and a descriptor head
convDa (256, 3x3, ReLU) + convDb (256, 1x1). 1,300,865 parameters.

Outputs (see ``checkpoints.ImageExtractor``):

- ``features``: conv4b output after ReLU, ``[B, 128, H/8, W/8]``;
- ``score_logits``: convPb output, ``[B, 65, H/8, W/8]`` (64 cell positions + dustbin);
- ``scores``: softmax over the 65 channels, dustbin dropped, the 64 channels of each cell rearranged into
  its 8x8 pixels (channel ``c`` -> row ``c // 8``, column ``c % 8``, as the Magic Leap demo does), giving
  ``[B, 1, H, W]``; the 64 probabilities of a cell sum to ``1 - p(dustbin) <= 1``;
- ``descriptors``: convDb output L2-normalised along channels, ``[B, 256, H/8, W/8]``.

Sizes not divisible by 8: the image is padded at the bottom and right to the next multiple of 8
(``pad_mode``, default ``"replicate"`` so that no artificial edge is created) so the 8x8 cell grid stays
anchored at the top-left pixel as in the official model; the full-resolution ``scores`` are cropped back to
``H x W`` and the cell-resolution maps keep ``ceil(H/8) x ceil(W/8)`` cells, the last row/column of cells
covering partly padded pixels.

Checkpoint layouts accepted by ``load_superpoint`` (a local path or a state dict; no download here):

- Magic Leap ``superpoint_v1.pth`` (magicleap/SuperPointPretrainedNetwork, ``demo_superpoint.py``,
  ``SuperPointNet``): a flat state dict of the 24 keys ``conv{1a,1b,2a,2b,3a,3b,4a,4b}``, ``convPa``,
  ``convPb``, ``convDa``, ``convDb`` x ``.weight``/``.bias``. This module's parameters carry exactly these
  names, so it loads with ``load_state_dict(strict=True)`` directly.
- LightGlue release ``superpoint_v1.pth`` (cvg/LightGlue ``lightglue/superpoint.py``, class ``SuperPoint``,
  URL ``.../releases/download/v0.1_arxiv/superpoint_v1.pth``): its module defines the same 24 conv names and
  shapes (descriptor_dim 256) and loads the file with a plain strict ``load_state_dict``, so the layout is
  identical to Magic Leap's and needs no mapping.
- The same keys with a ``module.`` prefix on every key (a ``DataParallel`` save), or wrapped in a dict under
  ``"state_dict"``: unwrapped explicitly. Anything else is rejected with one line naming the first
  unexpected or missing key.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

from einexus.errors import EinexusError
from einexus.models.blocks import pad_to_multiple
from einexus.models.checkpoints import (
    CheckpointSource,
    ImageExtractor,
    finish_loading,
    load_strict,
    read_checkpoint,
    source_label,
    strip_common_prefix,
    unwrap_state_dict,
)
from einexus.models.scores import logits_to_scores

CELL = 8
ENCODER_CHANNELS = (("conv1a", 1, 64), ("conv1b", 64, 64), ("conv2a", 64, 64), ("conv2b", 64, 64))
ENCODER_CHANNELS += (("conv3a", 64, 128), ("conv3b", 128, 128), ("conv4a", 128, 128), ("conv4b", 128, 128))
PAD_MODES = ("replicate", "reflect", "constant")


class SuperPoint(ImageExtractor):
    """SuperPoint with the Magic Leap parameter names (``conv1a`` ... ``convDb``)."""

    name = "superpoint"
    descriptor_dim = 256
    stride = CELL

    def __init__(self, pad_mode: str = "replicate") -> None:
        super().__init__()
        if pad_mode not in PAD_MODES:
            raise EinexusError(
                f"superpoint: pad_mode must be one of {', '.join(PAD_MODES)}, got '{pad_mode}'"
            )
        self.pad_mode = pad_mode
        for layer, c_in, c_out in ENCODER_CHANNELS:
            setattr(self, layer, nn.Conv2d(c_in, c_out, kernel_size=3, padding=1))
        self.convPa = nn.Conv2d(128, 256, kernel_size=3, padding=1)
        self.convPb = nn.Conv2d(256, CELL * CELL + 1, kernel_size=1)
        self.convDa = nn.Conv2d(128, 256, kernel_size=3, padding=1)
        self.convDb = nn.Conv2d(256, self.descriptor_dim, kernel_size=1)

    def encode(self, image: Tensor) -> Tensor:
        """Shared encoder on an image whose H and W are multiples of 8: conv4b after ReLU at H/8 x W/8."""
        x = image
        for index, (layer, _, _) in enumerate(ENCODER_CHANNELS):
            x = F.relu(getattr(self, layer)(x))
            if index in (1, 3, 5):
                x = F.max_pool2d(x, kernel_size=2, stride=2)
        return x

    def forward(self, image: Tensor) -> dict[str, Tensor]:
        self.check_image(image, min_size=CELL if self.pad_mode == "reflect" else 1)  # reflect: pad < size
        height, width = image.shape[-2:]
        image = pad_to_multiple(image, CELL, self.pad_mode)
        features = self.encode(image)
        logits = self.convPb(F.relu(self.convPa(features)))
        scores = logits_to_scores(logits, CELL, height, width)
        descriptors = F.normalize(self.convDb(F.relu(self.convDa(features))), p=2, dim=1)
        return {"features": features, "scores": scores, "descriptors": descriptors, "score_logits": logits}


def load_superpoint(
    source: CheckpointSource,
    *,
    freeze: bool = True,
    trusted: bool = False,
    weights_source: str | None = None,
    pad_mode: str = "replicate",
) -> SuperPoint:
    """SuperPoint with weights from a local checkpoint file or a state dict (layouts: module docstring).

    ``freeze`` (default) puts the model in eval mode with gradients off, as a frozen teacher E_I.
    ``weights_source`` overrides the recorded origin (default ``official:<file name>`` for a file).
    Raises ``einexus.errors.DataError`` (an ``EinexusError``) with one line naming the file and the key.
    """
    obj, label = read_checkpoint(source, trusted=trusted)
    state_dict = unwrap_state_dict(obj, label)
    state_dict = strip_common_prefix(state_dict, "module.")
    model = SuperPoint(pad_mode=pad_mode)
    load_strict(model, state_dict, label, "Magic Leap / LightGlue superpoint_v1.pth")
    return finish_loading(model, weights_source or source_label(source, "magicleap", official=True), freeze)
