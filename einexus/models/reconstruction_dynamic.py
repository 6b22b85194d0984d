"""HyperE2VID's dynamic decoder: per-pixel filters generated from a context of events and the last image.

Ercan et al. (IEEE TIP 2024) replace E2VID's first (lowest-resolution) decoder by a dynamic convolution. A
context fusion module concatenates the current voxel grid and the previous reconstruction, downsamples them
by 4 (bilinear) and applies a 3x3 conv (32 channels). A hypernetwork (conv-BN-tanh, conv-BN-tanh) turns the
context into, at every pixel, the coefficients of ``num_atoms`` atoms in a fixed multiscale Fourier-Bessel
basis. The dynamic convolution filters the upsampled decoder input with these per-pixel atoms (one response
per channel and atom) and mixes the responses with learned 1x1 "compositional coefficients". Attribute names
follow the authors' ``model/hyper/hyper_dynamic.py`` (``context_fusion.conv``, ``dynamic_atom_generation
.bases`` / ``.bases_net``, ``dynamic_conv.compositional_coefficients`` / ``.bias``), so their state dict loads
strictly; the basis is a buffer in that state dict, so loading replaces the basis built here.

Simplified: the authors sample the Fourier-Bessel functions with DCFNet's procedure (a finer grid, a
frequency cut-off, a tabulated list of Bessel zeros); here each function ``J_k(z_kq r) cos/sin(k theta)`` is
sampled directly on the kernel grid (radius ``half + 0.5``), ordered by the Bessel zero ``z_kq`` and
normalised to unit norm. Same family and count, not the same numbers.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy import special
from torch import Tensor, nn


def fourier_bessel_bases(kernel_size: int, per_scale: int) -> Tensor:
    """``[(kernel_size // 2) * per_scale, kernel_size**2]``: the first ``per_scale`` Fourier-Bessel functions
    on each odd grid 3x3, 5x5, ... up to the kernel, zero-padded to ``kernel_size`` (module docstring)."""
    scales = []
    for half in range(1, kernel_size // 2 + 1):
        coords = np.arange(-half, half + 1, dtype=np.float64)
        yy, xx = np.meshgrid(coords, coords, indexing="ij")
        r = np.hypot(xx, yy) / (half + 0.5)
        theta = np.arctan2(yy, xx)
        modes = sorted((float(z), k) for k in range(per_scale) for z in special.jn_zeros(k, per_scale))
        bases: list[np.ndarray] = []
        for z, k in modes:
            radial = np.where(r <= 1.0, special.jv(k, z * r), 0.0)
            for angular in [np.ones_like(theta)] if k == 0 else [np.cos(k * theta), np.sin(k * theta)]:
                basis = radial * angular
                norm = np.linalg.norm(basis)
                if norm > 1e-6:
                    bases.append(basis / norm)
            if len(bases) >= per_scale:
                break
        pad = kernel_size // 2 - half
        scales.append(np.pad(np.stack(bases[:per_scale]), ((0, 0), (pad, pad), (pad, pad))))
    return torch.from_numpy(np.concatenate(scales).reshape(-1, kernel_size * kernel_size)).float()


class ContextFusion(nn.Module):
    """``conv(downsample_4([voxel, previous image]))``: what the hypernetwork sees."""

    def __init__(self, c_in: int, c_out: int = 32, downsample: int = 4) -> None:
        super().__init__()
        self.scale = 1.0 / downsample
        self.conv = nn.Conv2d(c_in, c_out, 3, padding=1)

    def forward(self, voxel: Tensor, previous: Tensor) -> Tensor:
        context = torch.cat([voxel, previous], dim=1)
        small = F.interpolate(context, scale_factor=self.scale, mode="bilinear", align_corners=False)
        return self.conv(small)


class AtomGeneration(nn.Module):
    """The hypernetwork: per-pixel atoms ``[B, num_atoms, k*k, h, w]`` as combinations of the fixed bases."""

    def __init__(
        self, kernel_size: int, num_atoms: int = 6, per_scale: int = 6, c_context: int = 32, hidden: int = 64
    ) -> None:
        super().__init__()
        self.num_atoms = num_atoms
        self.register_buffer("bases", fourier_bessel_bases(kernel_size, per_scale))
        coefficients = num_atoms * self.bases.shape[0]
        self.bases_net = nn.Sequential(
            nn.Conv2d(c_context, hidden, 3, padding=1),
            nn.BatchNorm2d(hidden),
            nn.Tanh(),
            nn.Conv2d(hidden, coefficients, 3, padding=1),
            nn.BatchNorm2d(coefficients),
            nn.Tanh(),
        )

    def forward(self, context: Tensor) -> Tensor:
        b, _, h, w = context.shape
        coefficients = self.bases_net(context).view(b, self.num_atoms, self.bases.shape[0], h, w)
        return torch.einsum("bmnhw,nl->bmlhw", coefficients, self.bases)


class DynamicConv(nn.Module):
    """Filter every channel with the per-pixel atoms, then mix channel x atom responses by a learned 1x1."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, num_atoms: int = 6) -> None:
        super().__init__()
        self.kernel_size = kernel_size
        self.compositional_coefficients = nn.Parameter(torch.empty(c_out, c_in * num_atoms, 1, 1))
        self.bias = nn.Parameter(torch.zeros(c_out))
        nn.init.kaiming_normal_(self.compositional_coefficients, mode="fan_out", nonlinearity="relu")

    def forward(self, x: Tensor, atoms: Tensor) -> Tensor:
        b, c, h, w = x.shape
        k = self.kernel_size
        patches = F.unfold(x, k, padding=k // 2).view(b, c, k * k, h, w)
        responses = torch.einsum("bmlhw,bclhw->bcmhw", atoms, patches).reshape(b, -1, h, w)
        return F.conv2d(responses, self.compositional_coefficients, self.bias)


class DynamicUpsampleLayer(nn.Module):
    """HyperE2VID's first decoder: bilinear x2, then the dynamic convolution guided by the context, ReLU."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, num_bins: int) -> None:
        super().__init__()
        self.context_fusion = ContextFusion(num_bins + 1)
        self.dynamic_atom_generation = AtomGeneration(kernel_size)
        self.dynamic_conv = DynamicConv(c_in, c_out, kernel_size)

    def forward(self, x: Tensor, voxel: Tensor, previous: Tensor) -> Tensor:
        x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
        atoms = self.dynamic_atom_generation(self.context_fusion(voxel, previous))
        return F.relu(self.dynamic_conv(x, atoms))
