"""LightGlue on the depth-aware rig (the supplement's EVIMO2 experiment): trained on the event camera's
windows against the RGB camera's original frames, taken at the same instant.

A training pair is a frame ``i`` of a rig training sequence: side 0 is the rig's student on the event window
``[t_i - dt, t_i)`` of the event camera, side 1 E_I on the RGB frame ``i``. Ground-truth matches come from
each camera's own depth and intrinsics and the extrinsics ``T_rgb_event`` (``gt_matches`` with ``K1``).
The frames are ``lightglue.num_pairs + lightglue.val_pairs`` evenly spaced ones over the training
sequences (``evaluate.jobs.select_frames``), and both sides' features are computed in the job: a rig
recording is short, and no other job needs them. Training is the MVSEC LightGlue's (``train_matcher``).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

from einexus.data.sequence import Sequence
from einexus.errors import DataError, EinexusError
from einexus.evaluate.jobs import JobModels, select_frames
from einexus.features import DetectionConfig, image_features, student_input, student_window_features
from einexus.options import Opt
from einexus.steps.lightglue import OURS, Init, InitFrom, MatcherSpec, train_matcher
from einexus.steps.rig import open_rig
from einexus.train.lightglue_data import View, labelled_pair, stack_pairs

SOURCE_NOTE = " on the rig"


def frame_depth(seq: Sequence, index: int) -> np.ndarray:
    """The depth map taken at frame ``index``'s time (a rig recording has depth at every frame)."""
    matches = np.flatnonzero(seq.depth_t == seq.image_t[index])
    if len(matches) == 0:
        raise DataError(seq.path, f"has no depth at the time of frame {index}")
    return seq.depth(int(matches[0]))


def rig_lightglue_step(
    params: dict,
    init: Init,
    init_from: InitFrom,
    extractor_file: Path,
    student_file: Annotated[Path, Opt("the rig's distilled student", flag="--student")],
    event_sequences: Annotated[list[Path], "rig training sequences"],
    rgb_sequences: list[Path],
    out: Path,
    run_id: Path,
) -> None:
    """Train the rig's Ours LightGlue (module docstring) and save it with ``matcher_io.save_matcher``."""
    models = JobModels.load(params["evaluation"], "rpe", OURS, Path(extractor_file), Path(student_file))
    teacher, student, info = models.teacher, models.student, models.info
    spec = MatcherSpec(
        models.extractor, teacher.weights_source, teacher.descriptor_dim, OURS, init, info.student_source
    )
    detection = DetectionConfig.from_params(params["evaluation"])
    lg, seed, dt_s = params["lightglue"], params["seed"], info.dt_ms / 1000.0
    event_input = student_input(info, info.dt_ms, detection)
    with contextlib.ExitStack() as stack:
        events, rgbs, geometry = open_rig(stack, list(event_sequences), list(rgb_sequences))
        wanted = int(lg["num_pairs"]) + int(lg["val_pairs"])
        frames = select_frames(events, wanted, dt_s)
        if len(frames) < wanted:
            raise EinexusError(
                f"rig lightglue: {len(frames)} training frames have {info.dt_ms} ms of events before them, "
                f"fewer than the {wanted} asked for (lightglue.num_pairs + val_pairs)"
            )
        rng = np.random.default_rng([seed, 5])
        labelled = []
        for seq_name, i in frames:
            ev, rgb, g = events[seq_name], rgbs[seq_name], geometry[seq_name]
            with torch.inference_mode():
                f0, _ = student_window_features(student, event_input, ev, ev.image_t[i], detection)
                f1 = image_features(teacher, rgb.image(i), detection)
            view0 = View(f0, frame_depth(ev, i), g.K_event)
            view1 = View(f1, frame_depth(rgb, i), g.K_rgb)
            labelled.append(labelled_pair(view0, view1, g.T_rgb_event, int(lg["k"]), rng))
        first = events[frames[0][0]], rgbs[frames[0][0]]
        pair_set = stack_pairs(labelled, (first[0].width, first[0].height), (first[1].width, first[1].height))
        train_matcher(
            params, spec, init_from, pair_set, Path(out), Path(run_id), "rig_lightglue", None, SOURCE_NOTE
        )
