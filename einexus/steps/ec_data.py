"""EC data stage: synthesize EC-layout folders, and rectify EC folders into the normalized sequence."""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2

from einexus.data import ec
from einexus.data.rectify import Crop
from einexus.data.rectify_ec import rectify_ec
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic_ec import ECSequenceSpec, synthesize_ec_sequence
from einexus.provenance import provenance
from einexus.steps.data import sequence_seed
from einexus.tracking import job_run

MOTIONS = ("rotation", "translation", "6dof")


def motion_of(sequence: str) -> str:
    """EC names its recordings by motion (``shapes_rotation``, ``poster_6dof``); others move in 6 DoF."""
    suffix = sequence.rsplit("_", 1)[-1]
    return suffix if suffix in MOTIONS else "6dof"


def ec_spec(params: dict, sequence: str) -> ECSequenceSpec:
    """The synthetic recording ``sequence`` as ``ec.synthetic`` describes it."""
    syn = params["ec"]["synthetic"]
    cam = syn["camera"]
    motion = syn["motion"][motion_of(sequence)]
    return ECSequenceSpec(
        seed=sequence_seed(params["seed"], sequence),
        intrinsics=tuple(cam["intrinsics"]),
        distortion=tuple(cam["distortion"]),
        width=cam["width"],
        height=cam["height"],
        duration_s=syn["duration_s"],
        frame_rate=syn["frame_rate"],
        pose_rate=syn["pose_rate"],
        speed=motion["speed"],
        rotation_dps=motion["rotation_dps"],
        num_boxes=syn["num_boxes"],
        exposure=syn["exposure"],
        gamma=syn["gamma"],
        frame_noise=syn["frame_noise"],
        simulator=SimulatorParams(**syn["simulator"]),
    )


def synthesize_ec_step(params: dict, sequence: str, out_dir: Path, run_id: Path) -> None:
    """Render one synthetic recording into ``out_dir`` in EC's text layout."""
    spec = ec_spec(params, sequence)
    prov = provenance(params, spec.seed)
    tags = {"rule": "synthesize_ec_sequence", **prov}
    with job_run("data", f"synthesize ec {sequence}", {"sequence": sequence, **params}, tags, run_id) as run:
        run.log_metrics(synthesize_ec_sequence(spec, out_dir))
        _, files = ec.read_image_list(Path(out_dir) / "images.txt")
        with tempfile.TemporaryDirectory() as tmp:
            preview = Path(tmp) / f"{sequence}_middle_frame.png"
            cv2.imwrite(str(preview), ec.read_frame(files[len(files) // 2]))
            run.log_artifact(preview)


def rectify_ec_step(params: dict, sequence: str, folder: Path, out: Path, run_id: Path) -> None:
    """Undistort one EC folder (real or synthetic) into the normalized sequence file."""
    cfg = params["ec"]
    crop = Crop.from_config(cfg["crop"].get(sequence))
    prov = provenance(params, params["seed"])
    tags = {"rule": "rectify_ec", **prov}
    with job_run("data", f"rectify ec {sequence}", {"sequence": sequence, **params}, tags, run_id) as run:
        run.log_metrics(rectify_ec(folder, sequence, out, crop, cfg["source"], prov))
