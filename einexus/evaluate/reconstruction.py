"""Quality of reconstructed frames against ground truth: MSE and SSIM, with EVREAL's settings.

Both images are taken in ``[0, 1]`` (uint8 divided by 255, floats clipped to ``[0, 1]``, as EVREAL clips
before its metrics). MSE is the mean squared difference; SSIM is scikit-image's ``structural_similarity``
with Gaussian weights (sigma 1.5), population covariance and data range 1, EVREAL's call, computed frame by
frame. ``reconstruction_metrics`` gives per-frame arrays (of a single ``(H, W)`` frame or an
``(N, H, W)`` stack).
"""

from __future__ import annotations

import numpy as np
from skimage.metrics import structural_similarity

from einexus.errors import EinexusError


def as_unit(image: np.ndarray) -> np.ndarray:
    """An image as float64 in ``[0, 1]``: uint8 divided by 255, anything else clipped."""
    image = np.asarray(image)
    if image.dtype == np.uint8:
        return image.astype(np.float64) / 255.0
    return np.clip(image.astype(np.float64), 0.0, 1.0)


def _stacks(predictions: np.ndarray, references: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both as ``(N, H, W)`` in ``[0, 1]``; one-line EinexusError unless they are frames of one shape."""
    predictions, references = np.asarray(predictions), np.asarray(references)
    if predictions.ndim not in (2, 3) or predictions.shape != references.shape:
        raise EinexusError(
            f"reconstructed frames {predictions.shape} and ground truth {references.shape} "
            "must both be (H, W) or (N, H, W)"
        )
    if predictions.ndim == 2:
        predictions, references = predictions[None], references[None]
    return as_unit(predictions), as_unit(references)


def _ssim_per_frame(pred: np.ndarray, ref: np.ndarray) -> np.ndarray:
    values = [
        structural_similarity(
            r, p, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0
        )
        for p, r in zip(pred, ref, strict=True)
    ]
    return np.asarray(values, dtype=np.float64)


def reconstruction_metrics(predictions: np.ndarray, references: np.ndarray) -> dict[str, np.ndarray]:
    """``{"mse", "ssim"}``: one value per frame (module docstring)."""
    pred, ref = _stacks(predictions, references)
    return {"mse": np.mean((pred - ref) ** 2, axis=(1, 2)), "ssim": _ssim_per_frame(pred, ref)}
