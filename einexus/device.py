"""Which torch device a job runs on, from the config's ``device`` value (``auto``, ``cpu`` or ``cuda``)."""

from __future__ import annotations

import torch


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when a card is visible, else the CPU, so one config serves both machines."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def device_label(device: torch.device) -> str:
    """The device as a table names it: the card's model for CUDA, ``cpu`` otherwise."""
    if device.type == "cuda":
        return f"cuda ({torch.cuda.get_device_name(device)})"
    return device.type
