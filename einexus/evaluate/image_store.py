"""One side's features, computed once and read by every job: the image side of every evaluation (and the
event side of LightGlue's training pairs).

Why: a full-resolution teacher costs 1 to 2 s per frame on a CPU (SiLK, DISK), and the three RPE methods
and every similarity job of one extractor match against the same frames. The store holds E_I's keypoints,
scores and descriptors on each test frame that the pairs file or the similarity frame selection names,
and records the weights and detection settings that made them, so that a job cannot read features made
under another configuration.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from einexus.data.sequence import Sequence
from einexus.errors import DataError
from einexus.features import DetectionConfig, Features, image_features, student_input, student_window_features
from einexus.io import atomic_h5
from einexus.models.student_io import StudentInfo

FORMAT = "einexus-image-features/1"
DETECTION_ATTRS = ("k", "border", "nms_radius")


def _key(sequence: str, image_index: int) -> str:
    return f"{sequence}/{int(image_index)}"


def _write_store(
    path: Path,
    items: list[tuple[str, int]],
    features_of: Callable[[str, int], Features],
    detection: DetectionConfig,
    weights_source: str,
    desc: str,
    attrs: dict[str, str] | None = None,
) -> int:
    distinct = sorted({(s, int(i)) for s, i in items})
    with atomic_h5(Path(path)) as h5:
        h5.attrs["format"] = FORMAT
        h5.attrs["weights_source"] = weights_source
        for key, value in (attrs or {}).items():
            h5.attrs[key] = value
        for name in DETECTION_ATTRS:
            h5.attrs[name] = int(getattr(detection, name))
        for s, i in tqdm(distinct, desc=desc, unit="frame", mininterval=10):
            f = features_of(s, i)
            group = h5.create_group(_key(s, i))
            group["keypoints"] = f.keypoints
            group["scores"] = f.scores
            group["descriptors"] = f.descriptors
    return len(distinct)


def write_image_features(
    path: Path,
    model: nn.Module,
    sequences: dict[str, Sequence],
    frames: list[tuple[str, int]],
    detection: DetectionConfig,
    weights_source: str,
    reconstruction: tuple[str, str] | None = None,
) -> int:
    """E_I's features on each distinct frame, written atomically; returns the number of frames.

    ``sequences`` need only ``image(index)``: a baseline's reconstructions (``data.reconstructed``) pass
    for frames, with ``reconstruction = (method, its weights' source)`` recorded in the store.
    """

    def features_of(s: str, i: int) -> Features:
        with torch.inference_mode():
            return image_features(model, sequences[s].image(i), detection)

    attrs = None
    if reconstruction is not None:
        attrs = {"reconstruction_method": reconstruction[0], "reconstruction_source": reconstruction[1]}
    return _write_store(path, frames, features_of, detection, weights_source, "image features", attrs)


def write_event_features(
    path: Path,
    student: nn.Module,
    info: StudentInfo,
    sequences: dict[str, Sequence],
    frames: list[tuple[str, int]],
    dt_ms: int,
    detection: DetectionConfig,
) -> int:
    """E_E's features on the events of ``[t - dt_ms, t)`` before each distinct frame's time ``t``.

    Keyed like the image side, by the frame whose time ends the window; ``weights_source`` is the
    student's own label.
    """

    event_input = student_input(info, dt_ms, detection)

    def features_of(s: str, i: int) -> Features:
        seq = sequences[s]
        with torch.inference_mode():
            return student_window_features(student, event_input, seq, seq.image_t[i], detection)[0]

    return _write_store(path, frames, features_of, detection, info.student_source, "event features")


class ImageFeatureStore:
    """Read access to a file of ``write_image_features`` or ``write_event_features``, checked against what
    the job expects (the weights that made it and the detection settings)."""

    def __init__(self, h5: h5py.File, path: Path):
        self._h5 = h5
        self.path = path

    @classmethod
    def open(
        cls,
        path: Path,
        weights_source: str,
        detection: DetectionConfig,
        reconstruction_method: str | None = None,
    ) -> ImageFeatureStore:
        """``reconstruction_method``: the store must hold E_I on that baseline's reconstructions."""
        path = Path(path)
        try:
            h5 = h5py.File(path, "r")
        except (OSError, ValueError) as error:
            raise DataError(path, f"not a readable HDF5 file ({type(error).__name__})") from None
        store = cls(h5, path)
        try:
            store._check(weights_source, detection, reconstruction_method)
        except DataError:
            h5.close()
            raise
        return store

    @property
    def reconstruction_source(self) -> str:
        """The weights of the network whose reconstructions the features are on ("" for real frames)."""
        return str(self._h5.attrs.get("reconstruction_source", ""))

    def _check(
        self, weights_source: str, detection: DetectionConfig, reconstruction_method: str | None
    ) -> None:
        attrs = self._h5.attrs
        if attrs.get("format") != FORMAT:
            raise DataError(self.path, f"not an image-feature store (format {attrs.get('format')!r})")
        found = attrs.get("reconstruction_method")
        if found != reconstruction_method:

            def what(method: str | None) -> str:
                return f"reconstructions of {method}" if method else "real frames"

            expected = what(reconstruction_method)
            raise DataError(self.path, f"holds features of {what(found)}, but the job expects {expected}")
        made_with = attrs.get("weights_source")
        if made_with != weights_source:
            raise DataError(
                self.path, f"made with weights {made_with!r}, but the extractor holds {weights_source!r}"
            )
        for name in DETECTION_ATTRS:
            if int(attrs.get(name, -1)) != int(getattr(detection, name)):
                raise DataError(
                    self.path,
                    f"made with {name}={attrs.get(name)}, but the evaluation uses {getattr(detection, name)}",
                )

    def get(self, sequence: str, image_index: int) -> Features:
        key = _key(sequence, image_index)
        if key not in self._h5:
            raise DataError(self.path, f"no features of frame {int(image_index)} of sequence {sequence!r}")
        group = self._h5[key]
        try:
            return Features(
                np.asarray(group["keypoints"], np.float32),
                np.asarray(group["scores"], np.float32),
                np.asarray(group["descriptors"], np.float32),
            )
        except KeyError as error:
            raise DataError(self.path, f"frame {key} lacks {error.args[0]!r}") from None

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> ImageFeatureStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
