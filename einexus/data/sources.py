"""Where the real datasets live: one ``RemoteFile`` per file the workflow reads, at the hosts' own URLs.

* MVSEC (Zhu et al., RA-L 2018): ``{url}/{scene}/{sequence}_data.hdf5`` and ``_gt.hdf5``, and the
  calibration archive ``{url}/{scene}/{scene}_calib.zip`` (camchain YAML and the left rectification maps).
* EC (Mueggler et al., IJRR 2017): ``{url}/{sequence}.zip`` with ``events.txt``, ``images.txt``,
  ``images/``, ``groundtruth.txt`` and ``calib.txt``.

Neither host publishes checksums, so the first download pins each file's sha256 in the dataset's lock
file (``download.fetch``). ``url`` comes from the config, so a mirror or a test server can stand in.
"""

from __future__ import annotations

from einexus.data.download import RemoteFile
from einexus.names import scene_of

MVSEC_URL = "http://visiondata.cis.upenn.edu/mvsec"
EC_URL = "https://rpg.ifi.uzh.ch/datasets/davis"
MVSEC_KINDS = ("data", "gt")


def mvsec_recording(url: str, sequence: str, kind: str) -> RemoteFile:
    """One of a sequence's two HDF5 files (``kind``: data or gt)."""
    if kind not in MVSEC_KINDS:
        raise ValueError(f"MVSEC files are {' or '.join(MVSEC_KINDS)}, not {kind!r}")
    name = f"{sequence}_{kind}.hdf5"
    return RemoteFile(f"{url.rstrip('/')}/{scene_of(sequence)}/{name}", name)


def mvsec_calibration(url: str, scene: str) -> RemoteFile:
    name = f"{scene}_calib.zip"
    return RemoteFile(f"{url.rstrip('/')}/{scene}/{name}", name)


def ec_sequence(url: str, sequence: str) -> RemoteFile:
    name = f"{sequence}.zip"
    return RemoteFile(f"{url.rstrip('/')}/{name}", name)
