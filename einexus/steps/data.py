"""Data stage: synthesize MVSEC-layout files, and rectify MVSEC files into the normalized sequence."""

from __future__ import annotations

import tempfile
import zlib
from pathlib import Path

import cv2

from einexus.data import mvsec
from einexus.data.rectify import Crop, rectify_mvsec
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic import (
    CameraSpec,
    SequenceSpec,
    middle_frame,
    synthesize_sequence,
    synthetic_calibration,
)
from einexus.names import scene_of
from einexus.provenance import provenance
from einexus.tracking import job_run


def _camera_spec(cfg: dict) -> CameraSpec:
    cam = cfg["camera"]
    return CameraSpec(
        width=cam["width"], height=cam["height"], rectification_deg=tuple(cam["rectification_deg"])
    )


def sequence_seed(seed: int, sequence: str) -> int:
    """Each sequence's own seed, stable across runs and platforms."""
    return (seed * 1_000_003 + zlib.crc32(sequence.encode())) % (2**32)


def synthesize_calibration_step(params: dict, scene: str, out_dir: Path, run_id: Path) -> None:
    """Write the camchain YAML and event maps of one synthetic MVSEC scene."""
    prov = provenance(params)
    with job_run(
        "data",
        f"calibration {scene}",
        {"scene": scene, **params},
        {"rule": "synthesize_calibration", **prov},
        run_id,
    ) as run:
        calib = synthetic_calibration(_camera_spec(params["synthetic"]))
        files = mvsec.CalibrationFiles.in_dir(out_dir, scene)
        mvsec.write_calibration(files, calib)
        run.log_metrics({"fx": calib.camera.K[0, 0], "rect_fx": calib.P[0, 0]})
        run.log_artifact(files.camchain)


def synthetic_spec(syn: dict, seed: int, scene: str) -> SequenceSpec:
    """A synthetic recording's settings from the ``synthetic`` config section (also the rig's recordings)."""
    return SequenceSpec(
        seed=seed,
        scene=scene,
        duration_s=syn["duration_s"],
        frame_rate=syn["frame_rate"],
        pose_rate=syn["pose_rate"],
        speed=syn["speed"],
        rotation_dps=syn["rotation_dps"],
        num_boxes=syn["num_boxes"],
        exposure=syn["exposure"],
        gamma=syn["gamma"],
        frame_noise=syn["frame_noise"],
        simulator=SimulatorParams(**syn["simulator"]),
    )


def synthesize_sequence_step(
    params: dict, sequence: str, calib_dir: Path, data: Path, gt: Path, run_id: Path
) -> None:
    """Render one synthetic sequence in MVSEC's layout, through the calibration as the reader parses it."""
    seed = sequence_seed(params["seed"], sequence)
    scene = scene_of(sequence)
    spec = synthetic_spec(params["synthetic"], seed, "indoor" if scene.startswith("indoor") else "outdoor")
    prov = provenance(params, seed)
    tags = {"rule": "synthesize_sequence", **prov}
    with job_run("data", f"synthesize {sequence}", {"sequence": sequence, **params}, tags, run_id) as run:
        calib = mvsec.read_calibration(mvsec.CalibrationFiles.in_dir(calib_dir, scene))
        stats = synthesize_sequence(spec, calib, data, gt)
        run.log_metrics(stats)
        with tempfile.TemporaryDirectory() as tmp:
            preview = Path(tmp) / f"{sequence}_middle_frame.png"
            cv2.imwrite(str(preview), middle_frame(data))
            run.log_artifact(preview)


def rectify_step(
    params: dict, sequence: str, data: Path, gt: Path, calib_dir: Path, out: Path, run_id: Path
) -> None:
    """Rectify one MVSEC recording (real or synthetic) into the normalized sequence file."""
    crop = Crop.from_config(params["mvsec"]["crop"].get(sequence))
    prov = provenance(params, params["seed"])
    tags = {"rule": "rectify", **prov}
    with job_run("data", f"rectify {sequence}", {"sequence": sequence, **params}, tags, run_id) as run:
        files = mvsec.CalibrationFiles.in_dir(calib_dir, scene_of(sequence))
        counts = rectify_mvsec(data, gt, files, sequence, out, crop, params["mvsec"]["source"], prov)
        run.log_metrics(counts)
