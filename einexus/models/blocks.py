"""Layers the extractors share: the Conv-ReLU-BN block and two-stage head of SiLK and of the event student,
and bottom-right padding to a multiple of a network's stride."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn


def conv_relu_bn(c_in: int, c_out: int, padding: int, dilation: int = 1) -> nn.Sequential:
    """Conv3x3 -> ReLU -> BatchNorm (BN after ReLU, as SiLK and the authors' student); indices 0/1/2.

    ``padding == dilation`` keeps the spatial size of a dilated conv as ``padding=1`` does an undilated one.
    """
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel_size=3, padding=padding, dilation=dilation),
        nn.ReLU(),
        nn.BatchNorm2d(c_out),
    )


class ConvHead(nn.Module):
    """Conv3x3-ReLU-BN (``block1``) then Conv1x1-BN (``block2``): no ReLU on the output (logits)."""

    def __init__(self, in_channels: int, mid_channels: int, out_channels: int, padding: int) -> None:
        super().__init__()
        self.block1 = conv_relu_bn(in_channels, mid_channels, padding)
        self.block2 = nn.Sequential(
            nn.Conv2d(mid_channels, out_channels, kernel_size=1), nn.BatchNorm2d(out_channels)
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.block2(self.block1(x))


def pad_to_multiple(x: Tensor, multiple: int, mode: str = "constant") -> Tensor:
    """Pad at the bottom and right so H and W are multiples of ``multiple``: cells stay anchored at the
    top-left, and cropping ``[..., :H, :W]`` undoes it."""
    pad_h, pad_w = (-x.shape[-2]) % multiple, (-x.shape[-1]) % multiple
    return F.pad(x, (0, pad_w, 0, pad_h), mode=mode) if pad_h or pad_w else x
