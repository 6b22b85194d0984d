"""A baseline's reconstructed video of one sequence: one frame per image timestamp of the sequence.

Layout: ``images/data`` uint8 ``[N, H, W]`` and ``images/t`` float64 ``[N]``, with attributes ``format``,
``method`` (a ``models.reconstruction`` name), ``weights_source``, ``sequence``, and the quality against the
sequence's frames with the MLflow run that recorded it (``quality_<metric>``, ``run_id``). Frame ``i`` is the
network's output after the events up to ``images/t[i]``, so it stands in for the sequence's frame ``i``:
the evaluation reads it with the same index (``image(i)``) as it reads a real frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from einexus.data.h5 import open_h5, read, require
from einexus.errors import DataError
from einexus.io import atomic_h5

FORMAT = "einexus-reconstruction/1"


def write_reconstruction(
    path: str | Path,
    frames: np.ndarray,
    t: np.ndarray,
    method: str,
    weights_source: str,
    sequence: str,
    quality: dict[str, float] | None = None,
    run_id: str = "",
) -> None:
    """Write the frames atomically (a half-written file never passes for a finished one)."""
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 3 or len(frames) != len(t):
        got = f"{frames.dtype} {list(frames.shape)}"
        raise DataError(path, f"expected uint8 frames [N, H, W] for {len(t)} times, got {got}")
    with atomic_h5(Path(path)) as h5:
        h5.attrs.update(format=FORMAT, method=method, weights_source=weights_source, sequence=sequence)
        h5.attrs.update({f"quality_{k}": float(v) for k, v in (quality or {}).items()}, run_id=run_id)
        h5.create_dataset("images/data", data=frames, chunks=(1, *frames.shape[1:]), compression="gzip")
        h5.create_dataset("images/t", data=np.asarray(t, np.float64))


@dataclass
class Reconstruction:
    """Read access to a ``write_reconstruction`` file."""

    path: Path
    method: str
    weights_source: str
    sequence: str
    image_t: np.ndarray
    _h5: h5py.File = field(repr=False)

    @property
    def quality(self) -> dict[str, float]:
        """The recorded quality against the sequence's frames (``mse``, ``ssim``), if any."""
        return {k[8:]: float(v) for k, v in self._h5.attrs.items() if k.startswith("quality_")}

    @property
    def run_id(self) -> str:
        return str(self._h5.attrs.get("run_id", ""))

    @classmethod
    def open(cls, path: str | Path, image_t: np.ndarray | None = None) -> Reconstruction:
        """``image_t``: the sequence's frame times, which the reconstruction must match one for one."""
        h5 = open_h5(path)
        try:
            if h5.attrs.get("format") != FORMAT:
                raise DataError(path, f"not a reconstruction file (format {h5.attrs.get('format')!r})")
            for key in ("method", "weights_source", "sequence"):
                if key not in h5.attrs:
                    raise DataError(path, f"missing attribute '{key}'")
            require(h5, "images/data", ndim=3, kind="u")
            t = read(require(h5, "images/t", ndim=1, kind="f"))
            if len(t) != h5["images/data"].shape[0]:
                raise DataError(path, "images/data and images/t disagree in length")
            same = image_t is None or len(t) == len(image_t)
            aligned = same and (image_t is None or np.allclose(t, image_t, rtol=0, atol=1e-6))
            if not aligned:
                raise DataError(path, f"its {len(t)} frame times do not match the sequence's {len(image_t)}")
            attrs = {key: str(h5.attrs[key]) for key in ("method", "weights_source", "sequence")}
            return cls(path=Path(path), image_t=t, _h5=h5, **attrs)
        except Exception:
            h5.close()
            raise

    def image(self, index: int) -> np.ndarray:
        return read(self._h5["images/data"], index)

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> Reconstruction:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
