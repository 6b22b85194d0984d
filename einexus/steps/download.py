"""Download stage: real MVSEC files into ``mvsec.raw_dir`` and EC folders into ``ec.raw_dir``, in the layouts
the synthetic sources write too.

The rectification rules read the same paths whichever source made them, so switching ``mvsec.source`` (or
``ec.source``) from ``synthetic`` to ``real`` swaps only who writes ``data/raw/mvsec`` (``data/raw/ec``).
"""

from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath
from typing import Annotated

from einexus.data.download import fetch
from einexus.data.mvsec import CalibrationFiles
from einexus.data.sources import MVSEC_KINDS, ec_sequence, mvsec_calibration, mvsec_recording
from einexus.errors import DataError
from einexus.io import atomic_path
from einexus.names import EC_TEXT_FILES
from einexus.options import Opt


def _download_options(params: dict, dataset: str = "mvsec") -> dict:
    cfg = params["download"]
    return {"mirror": cfg["mirror"], "retries": cfg["retries"], "lock": params[dataset]["checksums"]}


def download_mvsec_recording_step(
    params: dict, sequence: str, kind: Annotated[str, Opt(choices=MVSEC_KINDS)], out: Path
) -> None:
    """``{sequence}_{kind}.hdf5`` from the MVSEC host (or the mirror), verified."""
    fetch(mvsec_recording(params["mvsec"]["url"], sequence, kind), out, **_download_options(params))


def download_mvsec_calibration_step(params: dict, scene: str, out_dir: Path) -> None:
    """``{scene}_calib.zip``, then its camchain YAML and left rectification maps into ``out_dir``."""
    archive = fetch(
        mvsec_calibration(params["mvsec"]["url"], scene),
        Path(out_dir).parent / f"{scene}_calib.zip",
        **_download_options(params),
    )
    wanted = CalibrationFiles.in_dir(out_dir, scene)
    try:
        with zipfile.ZipFile(archive) as zf:
            by_name = {Path(info.filename).name: info for info in zf.infolist() if not info.is_dir()}
            for target in (wanted.camchain, wanted.x_map, wanted.y_map):
                if target.name not in by_name:
                    raise DataError(archive, f"the archive has no {target.name}")
                with zf.open(by_name[target.name]) as source, atomic_path(target) as tmp:
                    tmp.write_bytes(source.read())
    except zipfile.BadZipFile as error:
        raise DataError(archive, f"not a readable zip archive ({error})") from None


def _ec_member(name: str) -> str | None:
    """Where an archive member goes in the sequence folder (None: not needed). A single top folder, as in
    ``boxes_rotation/events.txt``, is dropped; nothing can land outside the folder."""
    parts = PurePosixPath(name).parts
    for rel in (parts, parts[1:]):
        if len(rel) == 1 and rel[0] in EC_TEXT_FILES:
            return rel[0]
        if len(rel) == 2 and rel[0] == "images" and rel[1].endswith(".png"):
            return "/".join(rel)
    return None


def download_ec_sequence_step(params: dict, sequence: str, out_dir: Path) -> None:
    """``{sequence}.zip`` from the EC host (or the mirror); its text files and frames go into ``out_dir``."""
    out_dir = Path(out_dir)
    archive = fetch(
        ec_sequence(params["ec"]["url"], sequence),
        out_dir.parent / f"{sequence}.zip",
        **_download_options(params, "ec"),
    )
    try:
        with zipfile.ZipFile(archive) as zf:
            wanted = {}
            for info in zf.infolist():
                target = None if info.is_dir() else _ec_member(info.filename)
                if target is not None:
                    wanted[target] = info
            for name in EC_TEXT_FILES:
                if name not in wanted:
                    raise DataError(archive, f"the archive has no {name}")
            # frames first, the text files last: a listed frame is always there
            for target in sorted(wanted, key=lambda name: name in EC_TEXT_FILES):
                with zf.open(wanted[target]) as source, atomic_path(out_dir / target) as tmp:
                    tmp.write_bytes(source.read())
    except zipfile.BadZipFile as error:
        raise DataError(archive, f"not a readable zip archive ({error})") from None
