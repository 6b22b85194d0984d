"""The depth-aware rig (the supplement's EVIMO2 experiment) as workflow steps: synthesize the two cameras'
sequences, reproject RGB into the event camera for distillation, and estimate the extrinsic relative pose.

Methods of the pose evaluation: ``Ours`` (the student distilled on the reprojected sequences, on the event
window ``[t - infer_dt, t)``) and a reconstruction baseline (``evimo2.baseline``, HyperE2VID as in the
supplement: E_I on the network's frame at ``t``, reconstructed from the event camera's events). Side 1 is
always E_I on the RGB frame at ``t``. The matcher is MNN, or for Ours the LightGlue trained on the rig
(``steps.rig_lightglue``).
"""

from __future__ import annotations

import contextlib
from dataclasses import replace
from pathlib import Path
from typing import Annotated

from einexus.data.reconstructed import Reconstruction
from einexus.data.reproject import write_reprojected
from einexus.data.rig import RigGeometry, mount_pose, rig_geometry
from einexus.data.sequence import Sequence, open_sequences
from einexus.data.synthetic import SequenceSpec
from einexus.data.synthetic_rig import DATASET, RigCameraSpec, synthesize_rig_sequence
from einexus.errors import DataError, EinexusError
from einexus.evaluate.jobs import OURS, JobModels, select_frames
from einexus.evaluate.rig import evaluate_rig_pairs
from einexus.evaluate.summary import summarize, summary_metrics
from einexus.features import DetectionConfig, Features, image_features, student_input, student_window_features
from einexus.io import write_csv
from einexus.names import BASELINE_DISPLAY_NAMES, BASELINES
from einexus.options import Opt, OptionalStudentFile
from einexus.provenance import provenance
from einexus.steps.data import sequence_seed, synthetic_spec
from einexus.tracking import job_run


def rig_spec(params: dict, sequence: str) -> tuple[SequenceSpec, RigCameraSpec]:
    """Rig recording ``sequence``: the synthetic MVSEC source's scene, motion and sensor settings
    (``synthetic``, the rig's duration), seen by its camera and the RGB camera of ``evimo2.synthetic``."""
    syn, rig = params["synthetic"], params["evimo2"]["synthetic"]
    rgb = rig["rgb"]
    camera = RigCameraSpec(
        width=syn["camera"]["width"],
        height=syn["camera"]["height"],
        scale=rgb["scale"],
        hfov_deg=rgb["hfov_deg"],
        principal_offset=tuple(rgb["principal_offset"]),
        T_event_rgb=mount_pose(rgb["position_m"], rgb["rotation_deg"]),
    )
    recording = synthetic_spec(syn, sequence_seed(params["seed"], sequence), "indoor")
    return replace(recording, duration_s=rig["duration_s"]), camera


def synthesize_rig_step(
    params: dict,
    sequence: str,
    event_out: Annotated[Path, "the event camera's sequence file"],
    rgb_out: Annotated[Path, "the RGB camera's sequence file"],
    run_id: Path,
) -> None:
    """Render one rig recording into the event camera's and the RGB camera's sequence files."""
    spec, camera = rig_spec(params, sequence)
    prov = provenance(params, spec.seed)
    tags = {"rule": "synthesize_rig_sequence", **prov}
    with job_run(
        "data", f"synthesize evimo2 {sequence}", {"sequence": sequence, **params}, tags, run_id
    ) as run:
        run.log_metrics(synthesize_rig_sequence(spec, camera, sequence, Path(event_out), Path(rgb_out), prov))


def reproject_rig_step(params: dict, event: Path, rgb: Path, out: Path, run_id: Path) -> None:
    """The reprojected training sequence of one rig recording (``data.reproject``)."""
    prov = provenance(params, params["seed"])
    name = Path(event).stem
    tags = {"rule": "rig_reproject", **prov}
    with job_run("data", f"reproject evimo2 {name}", {"sequence": name, **params}, tags, run_id) as run:
        run.log_metrics(write_reprojected(Path(event), Path(rgb), Path(out), prov))


def _method_name(method: str) -> str:
    """The display name of a CLI method: ``ours`` or a reconstruction baseline's registry name."""
    if method == "ours":
        return OURS
    if method in BASELINE_DISPLAY_NAMES:
        return BASELINE_DISPLAY_NAMES[method]
    raise EinexusError(
        f"rig rpe: unknown method {method!r}; expected ours or one of {', '.join(BASELINE_DISPLAY_NAMES)}"
    )


def open_rig(
    stack: contextlib.ExitStack, event_paths: list[Path], rgb_paths: list[Path]
) -> tuple[dict[str, Sequence], dict[str, Sequence], dict[str, RigGeometry]]:
    events, rgbs = open_sequences(stack, event_paths), open_sequences(stack, rgb_paths)
    if set(events) != set(rgbs):
        raise DataError(
            rgb_paths[0], f"RGB sequences {sorted(rgbs)} do not pair with event sequences {sorted(events)}"
        )
    for seq in (*events.values(), *rgbs.values()):
        if seq.dataset != DATASET:
            raise DataError(seq.path, f"dataset is '{seq.dataset}', the rig evaluation needs '{DATASET}'")
    return events, rgbs, {name: rig_geometry(events[name], rgbs[name]) for name in events}


def _reconstructions(
    stack: contextlib.ExitStack, paths: list[Path], events: dict[str, Sequence], method: str
) -> tuple[dict[str, Reconstruction], str]:
    """Each event sequence's reconstruction by baseline ``method``, and the network's weights label."""
    recons = {}
    for path in paths:
        name = Path(path).stem
        if name not in events:
            raise DataError(path, f"reconstructs {name!r}, which is not among the rig's test sequences")
        rec = stack.enter_context(Reconstruction.open(path, events[name].image_t))
        if rec.method != method:
            raise DataError(path, f"holds a {rec.method} reconstruction, but the job evaluates {method}")
        recons[name] = rec
    if set(recons) != set(events):
        raise DataError(
            paths[0], f"expected a reconstruction of each of {sorted(events)}, got {sorted(recons)}"
        )
    sources = sorted({r.weights_source for r in recons.values()})
    if len(sources) != 1:
        raise DataError(paths[0], f"the reconstructions come from different weights: {sources}")
    return recons, sources[0]


def rig_rpe_step(
    params: dict,
    method: Annotated[str, Opt(choices=("ours", *BASELINES))],
    extractor_file: Path,
    event_sequences: list[Path],
    rgb_sequences: list[Path],
    infer_dt_ms: int,
    out: Path,
    summary: Path,
    run_id: Path,
    student_file: OptionalStudentFile = None,
    reconstructions: Annotated[list[Path] | None, "one per test sequence"] = None,
    matcher_file: Annotated[Path | None, "rig-lightglue output (method ours)"] = None,
) -> None:
    """Event camera vs RGB camera on ``evimo2.num_pairs`` evenly spaced test frames: per-pair CSV ``out`` and
    the one-row ``summary`` (task ``rpe``, dataset ``evimo2``).

    ``method``: ``ours`` (with ``student_file``) or a baseline's name (with its ``reconstructions``, one per
    test sequence). The frames are those whose ``infer_dt_ms`` window follows the first event, for every
    method alike. ``matcher_file``: a LightGlue trained on the rig (``steps.rig_lightglue``) instead of MNN.
    """
    display = _method_name(method)
    if (method == "ours") == bool(reconstructions):
        raise EinexusError(
            f"rig rpe: {display} {'takes no' if method == 'ours' else 'needs'} reconstructions"
        )
    if infer_dt_ms <= 0:
        raise EinexusError(f"rig rpe: infer_dt_ms must be positive, got {infer_dt_ms}")
    evaluation = params["evaluation"]
    detection = DetectionConfig.from_params(evaluation)
    with contextlib.ExitStack() as stack:
        events, rgbs, geometry = open_rig(stack, list(event_sequences), list(rgb_sequences))
        sizes = [(seq.width, seq.height) for seq in (next(iter(events.values())), next(iter(rgbs.values())))]
        models = JobModels.load(
            evaluation, "rpe", display, Path(extractor_file), student_file, matcher_file, *sizes
        )
        teacher, info, dt_s = models.teacher, models.info, infer_dt_ms / 1000.0
        meta = {
            "dataset": DATASET,
            "extractor": models.extractor,
            "method": display,
            "matcher": models.matcher.name,
            "teacher_source": teacher.weights_source,
            "matcher_source": "",
        }
        if models.matcher_info is not None:
            meta["matcher_source"] = models.matcher_info.description
        recons = {}
        if reconstructions:
            recons, meta["student_source"] = _reconstructions(stack, list(reconstructions), events, method)
        if info is not None:
            meta |= {
                "representation": info.representation,
                "train_dt_ms": str(info.dt_ms),
                "infer_dt_ms": str(infer_dt_ms),
                "losses": "+".join(info.losses),
                "student_source": info.student_source,
            }
        frames = select_frames(events, int(params["evimo2"]["num_pairs"]), dt_s)
        if not frames:
            raise EinexusError(
                f"rig rpe: no frame of {', '.join(events)} has {infer_dt_ms} ms of events before it"
            )
        pairs = [(name, index, float(events[name].image_t[index])) for name, index in frames]
        event_input = None if info is None else student_input(info, infer_dt_ms, detection)

        def event_side(name: str, index: int) -> tuple[Features, int | None]:
            if event_input is None:
                return image_features(teacher, recons[name].image(index), detection), None
            seq = events[name]
            return student_window_features(models.student, event_input, seq, seq.image_t[index], detection)

        def rgb_side(name: str, index: int) -> Features:
            return image_features(teacher, rgbs[name].image(index), detection)

        run_name = f"{DATASET}_rpe_{models.extractor}_{method}"
        if models.matcher_info is not None:
            run_name += f"_lg-{models.matcher_info.init}"
        # the param names the evaluate experiment's other runs are compared by, then the descriptive columns
        run_params = {"task": "rpe", "infer_dt_ms": infer_dt_ms, "weights_source": teacher.weights_source}
        run_params |= {**meta, **params}
        tags = {"rule": "rig_rpe", **provenance(params, params.get("seed"))}
        with job_run("evaluate", run_name, run_params, tags, run_id) as run:
            items = evaluate_rig_pairs(
                pairs, geometry, event_side, rgb_side, models.matcher, int(evaluation["min_matches"])
            )
            table = summarize(
                items, "rpe", {**meta, "run_id": run.run_id}, bool(evaluation["count_failures"])
            )
            for df, path in ((items, out), (table, summary)):
                write_csv(df, Path(path))
                run.log_artifact(path)
            run.log_metrics(summary_metrics(table))
