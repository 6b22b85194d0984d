"""Common interface of the image extractors E_I, parameter counting, and strict checkpoint loading.

Every image extractor (``SuperPoint`` in ``superpoint.py``, ``SiLK`` in ``silk.py``) is an
``ImageExtractor``: ``forward(image)`` takes a ``[B, 1, H, W]`` grey image in ``[0, 1]`` and returns a
dict with the keys of ``OUTPUT_KEYS``:

- ``features``: backbone feature map (what feature distillation compares),
- ``scores``: full-resolution score map ``[B, 1, H, W]`` in ``[0, 1]``,
- ``descriptors``: dense descriptor map, L2-normalised along channels,
- ``score_logits``: the detector head's pre-activation output (what score distillation compares).

Class attributes ``name``, ``descriptor_dim`` and ``stride`` (descriptor-map downsampling factor) describe
the extractor; the instance attribute ``weights_source`` says where its weights came from
(``"random-init"`` until a loader fills it in).

Loading boundary: the loaders take a local file path or an in-memory state dict and nothing else. Fetching
a release by URL and checking its sha256 belongs to a separate download module, which hands the verified
local path to ``load_superpoint`` / ``load_silk``. Loading is always strict: every key of the model must be
present with the right shape and no key may be left over; any mismatch is one ``DataError`` line naming the
file and the first offending key.
"""

from __future__ import annotations

import os
import pickle
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from einexus.errors import DataError, EinexusError

OUTPUT_KEYS = ("features", "scores", "descriptors", "score_logits")

CheckpointSource = str | os.PathLike | Mapping[str, Tensor]

STATE_DICT_LABEL = "<state dict>"


class ImageExtractor(nn.Module):
    """Base class of the image extractors E_I; subclasses set the class attributes and ``forward``."""

    name: str = "image-extractor"
    descriptor_dim: int = 0
    stride: int = 1
    feature_channels: int = 128  # channels of ``features``, the map L_feats distils

    def __init__(self) -> None:
        super().__init__()
        self.weights_source = "random-init"
        # Channels ``forward`` takes: 1 (a grey image) unless ``widen_input`` made the net read event bins.
        self.input_channels = 1

    def input_conv(self) -> nn.Conv2d:
        """The convolution that reads the input: the first ``Conv2d`` in module order (each subclass's)."""
        return next(m for m in self.modules() if isinstance(m, nn.Conv2d))

    def widen_input(self, channels: int) -> None:
        """Make the net read a ``channels``-bin event tensor instead of a grey image (a student's start).

        The input convolution's kernel over its image channels is summed into one grey kernel (DISK reads
        the grey image replicated to RGB, so its grey kernel is the sum of the three) and spread equally,
        ``1 / channels`` of it on each bin. Equal, because a bin is a slice of the window and the image
        teacher knows nothing of time: no slice should start out weighing more than another. Divided,
        so that the first layer then sees the bins' mean, which stays on the scale of an image's contrast
        as the number of bins grows (the voxel grid's non-zero cells have unit variance); the teacher's
        own biases and every later layer are kept as they are.
        """
        if not isinstance(channels, int) or isinstance(channels, bool) or channels < 1:
            raise EinexusError(f"{self.name}: input channels must be a positive integer, got {channels!r}")
        old = self.input_conv()
        grey = old.weight.detach().sum(dim=1, keepdim=True)
        new = nn.Conv2d(
            channels,
            old.out_channels,
            old.kernel_size,
            stride=old.stride,
            padding=old.padding,
            dilation=old.dilation,
            bias=old.bias is not None,
        )
        with torch.no_grad():
            new.weight.copy_(grey.expand(-1, channels, -1, -1) / channels)
            if old.bias is not None:
                new.bias.copy_(old.bias.detach())
        new.requires_grad_(old.weight.requires_grad)
        parent_name, _, child = next(n for n, m in self.named_modules() if m is old).rpartition(".")
        setattr(self.get_submodule(parent_name) if parent_name else self, child, new)
        self.input_channels = channels

    def check_image(self, image: Tensor, min_size: int = 1) -> None:
        """One-line EinexusError unless ``image`` is float ``[B, input_channels, H, W]``, H, W >= min_size."""
        channels = self.input_channels
        if not isinstance(image, Tensor) or image.dim() != 4 or image.shape[1] != channels:
            shape = list(image.shape) if isinstance(image, Tensor) else type(image).__name__
            kind = "a grey image tensor" if channels == 1 else "an event tensor"
            raise EinexusError(f"{self.name}: expected {kind} [B, {channels}, H, W], got {shape}")
        if not image.is_floating_point():
            raise EinexusError(f"{self.name}: expected a float image in [0, 1], got dtype {image.dtype}")
        if min(image.shape[-2:]) < min_size:
            raise EinexusError(
                f"{self.name}: image {image.shape[-2]}x{image.shape[-1]} is smaller than the minimum "
                f"{min_size}x{min_size}"
            )

    def forward(self, image: Tensor) -> dict[str, Tensor]:  # pragma: no cover - abstract
        raise NotImplementedError


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of scalar parameters of ``model`` (buffers such as BatchNorm running statistics excluded)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def _first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}".rstrip(": ")


def read_checkpoint(source: CheckpointSource, *, trusted: bool = False) -> tuple[object, str]:
    """Load a checkpoint file (or pass a state dict through); return ``(object, label)`` for messages.

    Files are read with ``torch.load(weights_only=True)``, which unpickles tensors and plain containers only.
    A file that needs arbitrary unpickling (e.g. a Lightning checkpoint whose hyper-parameters are custom
    objects) is refused unless ``trusted=True``; only pass that for a file whose checksum has been verified.
    """
    if isinstance(source, Mapping):
        return source, STATE_DICT_LABEL
    if not isinstance(source, (str, os.PathLike)):
        raise EinexusError(f"checkpoint must be a file path or a state dict, got {type(source).__name__}")
    path = Path(source)
    if not path.is_file():
        raise DataError(path, "checkpoint file not found")
    try:
        return torch.load(path, map_location="cpu", weights_only=True), str(path)
    except pickle.UnpicklingError as error:
        # torch wraps every failure of the restricted unpickler; only a disallowed class is a trust question
        found = re.search(r"GLOBAL (\S+) was not an allowed global", str(error))
        if found is None:
            detail = str(error).split("WeightsUnpickler error:", 1)[-1].strip().splitlines()
            reason = detail[0].strip() if detail else type(error).__name__
            raise DataError(path, f"not a readable PyTorch checkpoint ({reason})") from error
        if not trusted:
            raise DataError(
                path,
                f"checkpoint pickles {found.group(1)}, beyond tensors and plain containers; load it with "
                "trusted=True only if it comes from a checksum-verified source",
            ) from error
    except Exception as error:  # corrupt zip, truncated file, not a torch file at all
        raise DataError(path, f"not a readable PyTorch checkpoint ({_first_line(error)})") from error
    try:
        return torch.load(path, map_location="cpu", weights_only=False), str(path)
    except Exception as error:
        raise DataError(path, f"not a readable PyTorch checkpoint ({_first_line(error)})") from error


def unwrap_state_dict(obj: object, label: str) -> dict[str, Tensor]:
    """The flat ``{key: tensor}`` mapping in ``obj``: itself, or its ``"state_dict"`` entry (Lightning)."""
    if isinstance(obj, Mapping) and "state_dict" in obj and isinstance(obj["state_dict"], Mapping):
        obj = obj["state_dict"]
    if not isinstance(obj, Mapping) or not obj:
        raise DataError(label, f"no state dict found (got {type(obj).__name__})")
    for key, value in obj.items():
        if not isinstance(key, str):
            raise DataError(label, f"state dict key {key!r} is not a string")
        if not isinstance(value, Tensor):
            raise DataError(
                label, f"key '{key}' is a {type(value).__name__}, not a tensor; no state dict found"
            )
    return dict(obj)


def strip_common_prefix(state_dict: dict[str, Tensor], prefix: str) -> dict[str, Tensor]:
    """Remove ``prefix`` from every key when *all* keys carry it (e.g. ``module.`` from DataParallel)."""
    if state_dict and all(key.startswith(prefix) for key in state_dict):
        return {key[len(prefix) :]: value for key, value in state_dict.items()}
    return state_dict


def load_strict(
    model: nn.Module,
    state_dict: Mapping[str, Tensor],
    label: str,
    layout: str,
    source_name: Callable[[str], str] = lambda key: key,
) -> None:
    """``model.load_state_dict(strict=True)`` with a one-line DataError naming the first bad key.

    ``state_dict`` is already renamed to the model's own key names; ``source_name`` maps a renamed key back to
    its name in the source layout (and leaves other keys alone) so that messages spell keys as the checkpoint
    does.
    """
    expected = model.state_dict()
    missing = [key for key in expected if key not in state_dict]
    unexpected = [key for key in state_dict if key not in expected]
    problems = []
    if unexpected:
        more = f" (+{len(unexpected) - 1} more)" if len(unexpected) > 1 else ""
        problems.append(f"unexpected key '{source_name(unexpected[0])}'{more}")
    if missing:
        more = f" (+{len(missing) - 1} more)" if len(missing) > 1 else ""
        problems.append(f"missing key '{source_name(missing[0])}'{more}")
    if problems:
        raise DataError(label, f"does not match {layout} layout: " + ", ".join(problems))
    for key, target in expected.items():
        value = state_dict[key]
        if tuple(value.shape) != tuple(target.shape):
            raise DataError(
                label,
                f"key '{source_name(key)}' has shape {list(value.shape)}, {layout} layout expects "
                f"{list(target.shape)}",
            )
    model.load_state_dict(state_dict, strict=True)


def source_label(source: CheckpointSource, layout: str, official: bool) -> str:
    """Default ``weights_source``: ``official:<file>`` / ``file:<file>`` for a path, ``state-dict:<layout>``.

    "official" means the file has an official release's key layout; it is not a provenance check (the
    download module verifies checksums).
    """
    if isinstance(source, Mapping):
        return f"state-dict:{layout}"
    return f"{'official' if official else 'file'}:{Path(source).name}"


def finish_loading(model: ImageExtractor, weights_source: str, freeze: bool) -> ImageExtractor:
    """Record the weights' origin; a frozen teacher is put in eval mode with gradients off."""
    model.weights_source = weights_source
    if freeze:
        model.eval()
        model.requires_grad_(False)
    return model


def read_model_file(
    path: str | Path,
    file_format: str,
    what: str,
    info_fields: set[str],
    optional_fields: frozenset[str] = frozenset(),
) -> tuple[Any, dict]:
    """``(state dict, info dict)`` of an einexus model file ``{"format", "model", "info"}``.

    One-line ``DataError`` when the file is not of ``file_format`` or its info lacks one of ``info_fields``
    (other than ``optional_fields``, those older files may lack: the caller supplies their default) or has
    a field not among them.
    """
    obj, _ = read_checkpoint(path)
    if not isinstance(obj, dict) or obj.get("format") != file_format:
        raise DataError(path, f"not an einexus {what} file (expected format '{file_format}')")
    raw = obj.get("info")
    if not isinstance(raw, dict) or not info_fields - optional_fields <= set(raw) <= info_fields:
        missing = sorted(info_fields - optional_fields - set(raw or {}))
        raise DataError(path, f"{what} info is incomplete (missing {', '.join(missing) or 'nothing'})")
    return obj.get("model"), raw
