# Shared wiring: the validated configuration, paths, and the JSON parameter slices handed to each job.
import json
import os
import re
import shlex
import sys
from pathlib import Path

from einexus import __version__
from einexus.config import check_weight_files, command_line_config, ec_view, resolve
from einexus.errors import ConfigError
from einexus.names import BASELINE_DISPLAY_NAMES, EC_TEXT_FILES, EXTRACTORS, TRAINABLE_BASELINES, scene_of
from einexus.names import BASELINES, IMAGE_IMAGE, LIGHTGLUE_INITS, PRESET_ENV_VAR, REPRESENTATION_NAMES
from einexus.names import METHOD_SLUGS, OURS, TRAINED_LIGHTGLUE_INITS

try:
    CFG = resolve(
        config,
        Path(workflow.current_basedir).parent / "schemas" / "config.schema.yaml",
        overrides=command_line_config(workflow.config_settings.configfiles, workflow.config_settings.config),
    )
    check_weight_files(CFG)
except ConfigError as err:
    raise SystemExit(f"einexus: {err}")

# Every job records the run's preset (MLflow params, provenance, the tables' headers).
os.environ[PRESET_ENV_VAR] = CFG["preset"]
# Jobs inherit this; a tracking server exported by the user wins over the config's sqlite file.
os.environ.setdefault("MLFLOW_TRACKING_URI", CFG["mlflow"]["tracking_uri"])
MLFLOW_ARTIFACTS = CFG["mlflow"]["artifact_root"]
# Jobs find the `einexus` command beside Snakemake's own interpreter, so an unactivated venv works too.
shell.prefix(f"set -euo pipefail; export PATH={shlex.quote(str(Path(sys.executable).parent))}:$PATH; ")

MVSEC_RAW = CFG["mvsec"]["raw_dir"]
MVSEC_TRAIN = CFG["mvsec"]["train"]
MVSEC_TEST = CFG["mvsec"]["test"]
MVSEC_PAIRS = "data/benchmarks/mvsec_rpe.csv"
MVSEC_TRAIN_PAIRS = "data/benchmarks/mvsec_train_pairs.csv"
IMAGE_FEATURES = "data/features/mvsec/{extractor}_images.h5"
EC_IMAGE_FEATURES = "data/features/ec/{extractor}_images.h5"
EC_RAW = CFG["ec"]["raw_dir"]
EC_TRAIN = CFG["ec"]["train"]
EC_TEST = CFG["ec"]["test"]
EC_PAIRS = "data/benchmarks/ec_rpe.csv"
EC_CFG = ec_view(CFG)  # what EC's distillation and evaluation jobs read: EC's window and top-k
EC_EXTRACTORS = CFG["ec"]["extractors"]
EC_DT_MS = EC_CFG["lfd"]["dt_ms"]


wildcard_constraints:
    scene=r"[a-z_]+",
    sequence=r"[a-z_]+[0-9]+",
    ec_sequence=r"[a-z][a-z0-9_]*",  # EC names carry no number: shapes_rotation
    extractor="|".join(EXTRACTORS),
    representation="|".join(REPRESENTATION_NAMES),
    dt_ms=r"[0-9]+",
    losses=r"[a-z+]+",
    student=rf"({'|'.join(REPRESENTATION_NAMES)})_dt[0-9]+_[a-z+]+",
    method="|".join(slug for slug, m in METHOD_SLUGS.items() if m != OURS),  # Ours' files: ours-{student}
    init="|".join(TRAINED_LIGHTGLUE_INITS),  # the trainings; the evaluation rules also take "released"
    baseline="|".join(BASELINES),


def mvsec_raw(sequence, kind):
    """Where MVSEC keeps a recording's files, whether downloaded or synthesized."""
    return f"{MVSEC_RAW}/{scene_of(sequence)}/{sequence}_{kind}.hdf5"


def mvsec_calib_dir(scene):
    return f"{MVSEC_RAW}/{scene}/{scene}_calib"


def rectified(sequence):
    return f"data/rectified/mvsec/{sequence}.h5"


def ec_raw(sequence):
    """An EC sequence's folder, whether downloaded or synthesized."""
    return f"{EC_RAW}/{sequence}"


def ec_text_files(folder):
    """The text files of an EC folder, named as rule inputs or outputs (its frames are not declared)."""
    return {Path(name).stem: f"{folder}/{name}" for name in EC_TEXT_FILES}


def ec_rectified(sequence):
    return f"data/rectified/ec/{sequence}.h5"


def params_json(*sections, view=CFG):
    """The config slice a job uses, with the package version so that a new release reruns it."""
    return json.dumps(
        {"einexus_version": __version__, "seed": view["seed"], **{s: view[s] for s in sections}}, sort_keys=True
    )


def ec_params_json(*sections):
    """``params_json`` of EC's view of the config (``einexus.config.ec_view``)."""
    return params_json(*sections, view=EC_CFG)


def student_params_json(view=CFG):
    """``params_json("lfd", "evaluation")`` without ``lfd.curve``: what a student's distillation reads, so
    that the steps figure's settings retrain no student."""
    lfd = {k: v for k, v in view["lfd"].items() if k != "curve"}
    return params_json("lfd", "evaluation", view={**view, "lfd": lfd})


# What a teacher cache reads (einexus.steps.lfd.teacher_cache_step): the views and the teacher's detection,
# not the student's settings, so that a new student init or width reuses the cached targets.
TEACHER_CACHE_LFD_KEYS = ("crop", "views", "rotation_deg", "flips", "frame_teacher", "val_frames_per_sequence")
TEACHER_CACHE_LFD_KEYS += ("teacher_batch", "dt_ms", "ablations")


def teacher_cache_params_json(view=CFG):
    """The config slice of a teacher cache (``TEACHER_CACHE_LFD_KEYS`` and the evaluation's detection)."""
    lfd = {k: view["lfd"][k] for k in TEACHER_CACHE_LFD_KEYS}
    return params_json("lfd", "evaluation", view={**view, "lfd": lfd})


# results/figure_lfd_steps (lfd_curve.smk). What a curve job reads: the keys lfd_step trains with (the
# views come in as the teacher cache), the curve and the evaluation; not the ablations, nor the cache's keys.
LFD_CURVE_PARAMS = [
    *(f"lfd.{k}" for k in ("representation", "num_bins", "dt_ms", "losses", "epochs", "batch", "lr")),
    *(f"lfd.{k}" for k in ("weight_decay", "checkpoint_every", "precision", "student", "curve")),
    "evaluation",
]
LFD_CURVE_INITS = ["random", "teacher"]


def lfd_curve_csv(extractor, init):
    return f"results/lfd_steps/{extractor}_{init}.csv"


def params_json_of(*paths):
    """Like params_json, with only the dotted config paths named ("ec.synthetic"), so that a change to an
    unrelated key of the same section reruns nothing."""
    out = {"einexus_version": __version__, "seed": CFG["seed"]}
    for path in paths:
        *parents, leaf = path.split(".")
        src, dst = CFG, out
        for key in parents:
            src, dst = src[key], dst.setdefault(key, {})
        dst[leaf] = src[leaf]
    return json.dumps(out, sort_keys=True)


def official_weights(extractor):
    """The user's official weights file for ``extractor`` (an input, so a new file reruns), or none."""
    weights = CFG["extractors"][extractor]["weights"]
    return [weights] if weights else []


def extractor_params_json(extractor):
    """The ``extractors`` slice of one image extractor's job: its own weights (and training, when it trains
    here) beside the shared settings, so that another extractor's change reruns none of its chain."""
    section = CFG["extractors"]
    own = {k: v for k, v in section.items() if k not in EXTRACTORS and k != "training"}
    own[extractor] = section[extractor]
    if section[extractor]["weights"] is None and extractor in section["training"]:
        own["training"] = {k: v for k, v in section["training"].items() if k not in EXTRACTORS or k == extractor}
    return params_json("extractors", view={**CFG, "extractors": own})


def image_extractor(extractor):
    return f"models/image/{extractor}.pt"


def student_id(representation, dt_ms, losses):
    return f"{representation}_dt{dt_ms}_{losses}"


def student(extractor, sid, dataset="mvsec"):
    return f"models/lfd/{dataset}/{extractor}/{sid}.pt"


LFD = CFG["lfd"]
ABLATION = LFD["ablations"]
MAIN_STUDENT = student_id(LFD["representation"], LFD["dt_ms"], LFD["losses"])
EC_STUDENT = student_id(LFD["representation"], EC_DT_MS, LFD["losses"])  # the same student at EC's window
# RPE reads events over the students' window (lfd.dt_ms); similarity runs at every configured inference window.
RPE_DT_MS = LFD["dt_ms"]
SIM_DT_MS = CFG["evaluation"]["similarity"]["infer_dt_ms"]


def rpe_summary(extractor, method, matcher_slug="mnn", dataset="mvsec"):
    return f"results/eval/{dataset}/rpe/{extractor}/{method}_{matcher_slug}.summary.csv"


LG = CFG["lightglue"]
# The lightglue keys that select the training pairs: all that the training feature stores read, so that
# a change to the training schedule re-extracts no features.
LIGHTGLUE_PAIRS = ["lightglue.num_pairs", "lightglue.val_pairs", "lightglue.frame_stride"]
# The lightglue keys a matcher's training reads. Not `official` or `finetune` (the init comes in as
# --init-from) nor the figures' `curve` and `figure_extractor`, so that changing those retrains nothing.
LIGHTGLUE_TRAINING = [
    *LIGHTGLUE_PAIRS,
    "lightglue.k",
    "lightglue.steps",
    "lightglue.batch",
    "lightglue.lr",
    "lightglue.checkpoint_every",
    "lightglue.val_every",
]


def matcher(extractor, method, init):
    return f"models/lightglue/mvsec/{extractor}/{method}_{init}.pt"


def lightglue_official(extractor):
    """The image-image LightGlue a fine-tuning of ``extractor`` starts from, or None offline."""
    return LG["official"].get(extractor)


def lightglue_matchers(extractor):
    """(method, init) of every LightGlue the RPE table has for ``extractor`` (see config.yaml): f.s., f.t.
    where configured, and the released one (no training here) where ``lightglue.official`` names it."""
    methods = ["image-image", f"ours-{MAIN_STUDENT}"]
    inits = ["scratch", "finetune"] if extractor in LG["finetune"] else ["scratch"]
    inits += ["released"] if lightglue_official(extractor) else []
    return [
        (m, i)
        for m in methods
        for i in inits
        if not (m == "image-image" and i == "finetune" and not lightglue_official(extractor))
    ]


def _lightglue_init(extractor, method, init):
    if init == "scratch":
        return None
    official = lightglue_official(extractor)
    if official:
        return official
    if method == "image-image":
        raise ValueError(f"no official image-image LightGlue for {extractor} to fine-tune")
    return matcher(extractor, "image-image", "scratch")


def lightglue_init_input(extractor, method, init):
    """The file a matcher starts from, as a named input (none for scratch or bundled weights)."""
    source = _lightglue_init(extractor, method, init)
    return {"init": source} if source and not source.startswith("bundled:") else {}


def lightglue_init_from(extractor, method, init):
    source = _lightglue_init(extractor, method, init)
    return f"--init-from {shlex.quote(source)}" if source else ""


def lightglue_released_input(extractor):
    """The released LightGlue of ``extractor`` as a named input (none when it is bundled)."""
    official = lightglue_official(extractor)
    if not official:
        raise ValueError(f"no released LightGlue for {extractor} (lightglue.official.{extractor})")
    return {} if official.startswith("bundled:") else {"official": official}


def similarity_summary(extractor, method, infer_dt_ms, dataset="mvsec"):
    return f"results/eval/{dataset}/similarity/{extractor}/{method}_infer{infer_dt_ms}_mnn.summary.csv"


def ours_similarity_summary(extractor, representation, dt_ms, losses, infer_dt_ms):
    return similarity_summary(extractor, f"ours-{student_id(representation, dt_ms, losses)}", infer_dt_ms)


def eval_outputs(task, stem, dataset="mvsec"):
    """The three outputs of an evaluation job; ``stem`` may hold wildcards."""
    base = f"results/eval/{dataset}/{task}/{{extractor}}/{stem}"
    return {"per_item": f"{base}.csv", "summary": f"{base}.summary.csv", "run_id": f"{base}.csv.run_id"}


BASE = CFG["baselines"]
FIRENET_DOWNLOAD = "models/reconstruction/firenet_official.pth"
RECONSTRUCTED_FEATURES = "data/features/mvsec/{extractor}_{baseline}.h5"
EC_RECONSTRUCTED_FEATURES = "data/features/ec/{extractor}_{baseline}.h5"


def reconstruction_weights(baseline):
    """The weights a baseline reconstructs with: the user's file, the downloaded one, or trained here."""
    weights = BASE["weights"][baseline]
    if weights == "download":
        return FIRENET_DOWNLOAD
    return weights or f"models/reconstruction/{baseline}.pt"


RUN_BASELINES = [b for b in BASE["methods"] if BASE["weights"][b] or b in TRAINABLE_BASELINES]
SKIPPED_BASELINES = [b for b in BASE["methods"] if b not in RUN_BASELINES]
TIMED_WITH = CFG["inference_time"]["baselines"]  # the extractor each baseline's latency is measured with


def reconstructed(baseline, sequence, dataset="mvsec"):
    return f"data/reconstructed/{dataset}/{baseline}/{sequence}.h5"


def baseline_similarity_summary(extractor, baseline, dataset="mvsec"):
    """A reconstruction does not depend on an inference window: one similarity job per baseline."""
    return f"results/eval/{dataset}/similarity/{extractor}/{baseline}_mnn.summary.csv"


def image_image_matcher_slugs(extractor):
    """The LightGlue slugs of the Image-Image rows, which the baselines share."""
    return [f"lg-{i}" for m, i in lightglue_matchers(extractor) if m == "image-image"]


def matcher_label(slug):
    """A matcher slug's label in the tables: mnn -> MNN, lg-<init> -> LIGHTGLUE_INITS[init]."""
    return "MNN" if slug == "mnn" else LIGHTGLUE_INITS[slug.removeprefix("lg-")]


def baseline_matcher(w):
    """MNN, or the Image-Image LightGlue of this extractor (a baseline matches frame to frame)."""
    return {} if w.matcher == "mnn" else {"matcher": matcher(w.extractor, "image-image", w.matcher[3:])}


# The depth-aware rig (workflow/rules/rig.smk): the supplement's EVIMO2 experiment on synthetic data.
RIG = CFG["evimo2"]
RIG_TRAIN = RIG["train"]
RIG_TEST = RIG["test"]
RIG_EXTRACTORS = RIG["extractors"]
RIG_DT_MS = LFD["dt_ms"]  # Ours on the rig is the main student (MAIN_STUDENT), distilled on the rig's data
RIG_BASELINE = RIG["baseline"]


def rig_lightglue_init(extractor):
    """The rig's LightGlue starts as the MVSEC Ours f.t. does (an image-image LightGlue) where it has one."""
    return "finetune" if extractor in LG["finetune"] else "scratch"


def rig_file(camera, sequence):
    """A rig sequence file: camera ``event``, ``rgb`` or ``reprojected`` (RGB in the event camera)."""
    return f"data/rectified/evimo2/{camera}/{sequence}.h5"


def rig_files(camera, sequences):
    return [rig_file(camera, s) for s in sequences]


# results/diagnostics_{extractor} (workflow/rules/diagnostics.smk): the RPE jobs on validation pairs
VAL_PAIRS = "data/benchmarks/mvsec_val_pairs.csv"
VAL_IMAGE_FEATURES = "data/features/mvsec_val/{extractor}_images.h5"
DIAGNOSED_METHODS = ["image-image", "teacher-events", f"ours-{MAIN_STUDENT}"]
DIAGNOSED_EXTRACTORS = CFG["diagnostics"]["extractors"]


def validation_rpe(extractor, method):
    return f"results/eval/mvsec_val/rpe/{extractor}/{method}_mnn.csv"


def diagnosed_student(w):
    """The student a validation RPE job of Ours reads, as a named input (none for the other methods)."""
    sid = w.diagnosed.removeprefix("ours-")
    return {"student": student(w.extractor, sid)} if sid != w.diagnosed else {}
