"""Layers of the recurrent event-to-video networks (E2VID family), named as in the released checkpoints.

Attribute names follow rpg_e2vid / EVREAL's ``model/submodules.py``: ``conv2d`` in a conv layer,
``conv1``/``conv2`` in a residual block, ``conv`` + ``recurrent_block`` in a recurrent layer, ``Gates`` in a
ConvLSTM and ``reset_gate``/``update_gate``/``out_gate`` in a ConvGRU. An official state dict therefore loads
strictly without renaming. There are no normalisation layers: FireNet and E2VID+ were trained with
``norm: none``. The recurrent cells' own convolutions are 3x3, whatever the layer's kernel.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

LSTMState = tuple[Tensor, Tensor]


class ConvLayer(nn.Module):
    """Conv2d (``conv2d``, 'same' padding) then ReLU; ``relu=False`` for a prediction layer."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, stride: int = 1, relu: bool = True) -> None:
        super().__init__()
        self.conv2d = nn.Conv2d(c_in, c_out, kernel_size, stride, padding=kernel_size // 2)
        self.relu = relu

    def forward(self, x: Tensor) -> Tensor:
        y = self.conv2d(x)
        return F.relu(y) if self.relu else y


class UpsampleConvLayer(ConvLayer):
    """Bilinear x2 upsampling, then conv + ReLU: E2VID+'s ``use_upsample_conv`` decoder (no checkerboard)."""

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False))


class ResidualBlock(nn.Module):
    """``relu(x + conv2(relu(conv1(x))))`` with 3x3 convolutions and a constant width."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(x + self.conv2(F.relu(self.conv1(x))))


class ConvGRU(nn.Module):
    """Convolutional GRU cell; the state is the hidden map (zeros when ``None``).

    ``h' = (1 - z) * h + z * tanh(W_o [x, r * h])``, ``z = sigmoid(W_z [x, h])``, ``r = sigmoid(W_r [x, h])``.
    Gate weights start orthogonal with zero bias, as in the FireNet release's training code.
    """

    def __init__(self, channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        pad = kernel_size // 2
        self.reset_gate = nn.Conv2d(2 * channels, channels, kernel_size, padding=pad)
        self.update_gate = nn.Conv2d(2 * channels, channels, kernel_size, padding=pad)
        self.out_gate = nn.Conv2d(2 * channels, channels, kernel_size, padding=pad)
        for gate in (self.reset_gate, self.update_gate, self.out_gate):
            nn.init.orthogonal_(gate.weight)
            nn.init.zeros_(gate.bias)

    def forward(self, x: Tensor, h: Tensor | None) -> Tensor:
        if h is None:
            h = torch.zeros_like(x)
        xh = torch.cat([x, h], dim=1)
        update = torch.sigmoid(self.update_gate(xh))
        reset = torch.sigmoid(self.reset_gate(xh))
        candidate = torch.tanh(self.out_gate(torch.cat([x, reset * h], dim=1)))
        return h * (1 - update) + candidate * update


class ConvLSTM(nn.Module):
    """Convolutional LSTM cell; the state is ``(hidden, cell)`` (zeros when ``None``).

    One conv (``Gates``) over ``[x, h]`` gives the input, forget ("remember"), output and candidate gates in
    that channel order, the order the released E2VID weights were trained with.
    """

    def __init__(self, c_in: int, hidden: int, kernel_size: int = 3) -> None:
        super().__init__()
        self.hidden = hidden
        self.Gates = nn.Conv2d(c_in + hidden, 4 * hidden, kernel_size, padding=kernel_size // 2)

    def forward(self, x: Tensor, state: LSTMState | None) -> LSTMState:
        if state is None:
            zeros = x.new_zeros(x.shape[0], self.hidden, *x.shape[2:])
            state = (zeros, zeros)
        h, c = state
        i, f, o, g = self.Gates(torch.cat([x, h], dim=1)).chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c), c


class RecurrentLayer(nn.Module):
    """``conv`` (any feed-forward block) then a recurrent cell; returns the cell's output and its state."""

    def __init__(self, conv: nn.Module, recurrent_block: ConvGRU | ConvLSTM) -> None:
        super().__init__()
        self.conv = conv
        self.recurrent_block = recurrent_block

    def forward(self, x: Tensor, state: Tensor | LSTMState | None) -> tuple[Tensor, Tensor | LSTMState]:
        state = self.recurrent_block(self.conv(x), state)
        return (state[0] if isinstance(state, tuple) else state), state
