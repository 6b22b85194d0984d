"""The normalized, rectified sequence file that every later stage reads (see docs/architecture.md).

Layout: ``events/{x,y}`` float32 rectified coordinates, ``events/t`` float64 s, ``events/p`` int8 ±1,
``events/ms_to_idx`` (first event index at or after each millisecond since ``events.attrs['t0']``),
``images/{data,t}``, ``depth/{data,t}``, ``poses/{T_w_c,t}``; attributes K, width, height, dataset, sequence,
source and provenance. The depth group is optional: EC recordings have poses but no depth, and a stage that
needs depth gets a one-line DataError from ``Sequence.depth`` (or its own check) instead of empty results.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from einexus.data.h5 import check_sorted, open_h5, read, require
from einexus.errors import DataError, EinexusError
from einexus.geometry import interpolate_poses, is_rotation


@dataclass
class EventWindow:
    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def ms_to_idx(t: np.ndarray, t0: float) -> np.ndarray:
    """Index of the first event at or after each whole millisecond since ``t0``."""
    if len(t) == 0:
        return np.zeros(1, dtype=np.int64)
    n_ms = int(np.ceil((t[-1] - t0) * 1000.0)) + 2
    return np.searchsorted(t, t0 + np.arange(n_ms) / 1000.0, side="left").astype(np.int64)


class SequenceWriter:
    """Builds a sequence file; events arrive in time-ordered chunks, so no sequence need fit in memory."""

    def __init__(self, h5: h5py.File, K: np.ndarray, width: int, height: int, attrs: dict):
        self.h5 = h5
        for key, value in attrs.items():
            h5.attrs[key] = value
        h5.attrs["K"] = K
        h5.attrs["width"] = width
        h5.attrs["height"] = height
        ev = h5.create_group("events")
        chunk = (1 << 16,)
        ev.create_dataset("x", (0,), np.float32, maxshape=(None,), chunks=chunk)
        ev.create_dataset("y", (0,), np.float32, maxshape=(None,), chunks=chunk)
        ev.create_dataset("t", (0,), np.float64, maxshape=(None,), chunks=chunk)
        ev.create_dataset("p", (0,), np.int8, maxshape=(None,), chunks=chunk)

    def append_events(self, x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray) -> None:
        ev = self.h5["events"]
        n0 = ev["t"].shape[0]
        for key, values in (("x", x), ("y", y), ("t", t), ("p", p)):
            ev[key].resize((n0 + len(values),))
            ev[key][n0:] = values

    def finish(
        self,
        images: np.ndarray,
        image_t: np.ndarray,
        depth: np.ndarray | None,
        depth_t: np.ndarray | None,
        T_w_c: np.ndarray,
        pose_t: np.ndarray,
    ) -> None:
        """Write frames, depth (``None``: the recording has none) and poses, and index the events by
        millisecond."""
        t = self.h5["events/t"][:]
        t0 = float(t[0]) if len(t) else float(image_t[0])
        self.h5["events"].attrs["t0"] = t0
        self.h5["events"].create_dataset("ms_to_idx", data=ms_to_idx(t, t0))
        self.h5.create_dataset("images/data", data=images, chunks=(1, *images.shape[1:]))
        self.h5.create_dataset("images/t", data=image_t)
        if depth is not None:
            self.h5.create_dataset("depth/data", data=depth.astype(np.float32), chunks=(1, *depth.shape[1:]))
            self.h5.create_dataset("depth/t", data=depth_t)
        self.h5.create_dataset("poses/T_w_c", data=T_w_c)
        self.h5.create_dataset("poses/t", data=pose_t)


@dataclass
class Sequence:
    """Read access to a normalized sequence file, checked on open."""

    path: Path
    K: np.ndarray
    width: int
    height: int
    name: str
    dataset: str  # "mvsec", "ec" or "evimo2": which benchmark's settings and tables the sequence belongs to
    image_t: np.ndarray
    depth_t: np.ndarray
    pose_t: np.ndarray
    T_w_c: np.ndarray
    has_depth: bool
    _h5: h5py.File = field(repr=False)

    @classmethod
    def open(cls, path: str | Path) -> Sequence:
        f = open_h5(path)
        try:
            for key in ("K", "width", "height", "sequence", "dataset"):
                if key not in f.attrs:
                    raise DataError(path, f"missing attribute '{key}'")
            for key, kind in (("events/x", "f"), ("events/y", "f"), ("events/t", "f"), ("events/p", "i")):
                require(f, key, ndim=1, kind=kind)
            require(f, "events/ms_to_idx", ndim=1, kind="iu")
            width, height = int(f.attrs["width"]), int(f.attrs["height"])
            require(f, "images/data", ndim=3, kind="u", trailing=(height, width))
            has_depth = "depth" in f
            if has_depth:
                require(f, "depth/data", ndim=3, kind="f", trailing=(height, width))
            require(f, "poses/T_w_c", ndim=3, kind="f", trailing=(4, 4))
            groups = ("images", "depth", "poses") if has_depth else ("images", "poses")
            times = {k: read(require(f, f"{k}/t", ndim=1, kind="f")) for k in groups}
            times.setdefault("depth", np.zeros(0))
            for k, values in times.items():
                check_sorted(values, str(path), f"{k}/t", strict=k == "poses")
            poses = read(f["poses/T_w_c"])
            if len(poses) != len(times["poses"]) or len(poses) < 2:
                raise DataError(path, "poses/T_w_c and poses/t disagree in length or hold fewer than 2 poses")
            bad = [i for i, T in enumerate(poses) if not is_rotation(T[:3, :3])]
            if bad:
                raise DataError(path, f"poses/T_w_c[{bad[0]}] is not a rotation")
            return cls(
                path=Path(path),
                K=np.asarray(f.attrs["K"], dtype=np.float64),
                width=width,
                height=height,
                name=str(f.attrs["sequence"]),
                dataset=str(f.attrs["dataset"]),
                image_t=times["images"],
                depth_t=times["depth"],
                pose_t=times["poses"],
                T_w_c=poses,
                has_depth=has_depth,
                _h5=f,
            )
        except Exception:
            f.close()
            raise

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> Sequence:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def num_events(self) -> int:
        return int(self._h5["events/t"].shape[0])

    @property
    def first_event_t(self) -> float:
        return float(self._h5["events/t"][0]) if self.num_events else np.inf

    def events_between(self, t_start: float, t_end: float) -> EventWindow:
        """Events with t_start <= t < t_end, found by two millisecond lookups and a short search."""
        ev = self._h5["events"]
        index = ev["ms_to_idx"]
        t0 = float(ev.attrs["t0"])
        last = len(index) - 1
        lo_ms = int(np.clip(np.floor((t_start - t0) * 1000.0), 0, last))
        hi_ms = int(np.clip(np.ceil((t_end - t0) * 1000.0) + 1, 0, last))
        lo, hi = int(index[lo_ms]), int(index[hi_ms])  # the last entry lies past the final event
        t = read(ev["t"], slice(lo, hi))
        a = lo + int(np.searchsorted(t, t_start, side="left"))
        b = lo + int(np.searchsorted(t, t_end, side="left"))
        sl = slice(a, b)
        return EventWindow(read(ev["x"], sl), read(ev["y"], sl), read(ev["t"], sl), read(ev["p"], sl))

    def image(self, index: int) -> np.ndarray:
        return read(self._h5["images/data"], index)

    def images(self) -> np.ndarray:
        """Every frame ``[N, H, W]`` in one read, for steps that take a whole sequence (reconstruction)."""
        return read(self._h5["images/data"])

    def depth(self, index: int) -> np.ndarray:
        if not self.has_depth:
            raise DataError(self.path, "holds no depth (EC recordings have none), but this step needs depth")
        d = read(self._h5["depth/data"], index).astype(np.float32)
        d[~(d > 0)] = np.nan  # negative or zero depth is unknown, not a surface at the camera
        return d

    def pose_at(self, t: np.ndarray | float) -> np.ndarray:
        """T_w_c at the given time(s): linear translation, slerp rotation."""
        return interpolate_poses(self.pose_t, self.T_w_c, t)

    def nearest_image(self, t: float) -> int:
        return int(np.argmin(np.abs(self.image_t - t)))


def open_sequences(stack: contextlib.ExitStack, paths: list[Path]) -> dict[str, Sequence]:
    """The sequence files ``paths``, opened in ``stack`` and keyed by file stem (the sequence name)."""
    seqs: dict[str, Sequence] = {}
    for p in paths:
        stem = Path(p).stem
        if stem in seqs:
            raise EinexusError(f"two sequence files are named {stem!r}")
        seqs[stem] = stack.enter_context(Sequence.open(p))
    return seqs
