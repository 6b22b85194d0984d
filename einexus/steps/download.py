"""Download stage: real MVSEC files into ``mvsec.raw_dir``, in the layout the synthetic source writes too.

The rectification rule reads the same paths whichever source made them, so switching
``mvsec.source`` from ``synthetic`` to ``real`` swaps only who writes ``data/raw/mvsec``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from einexus.data.download import fetch
from einexus.data.mvsec import CalibrationFiles
from einexus.data.sources import mvsec_calibration, mvsec_recording
from einexus.errors import DataError
from einexus.io import atomic_path


def _download_options(params: dict) -> dict:
    cfg = params["download"]
    return {"mirror": cfg["mirror"], "retries": cfg["retries"], "lock": params["mvsec"]["checksums"]}


def download_mvsec_recording_step(params: dict, sequence: str, kind: str, out: Path) -> None:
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
