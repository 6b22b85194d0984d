"""The names that the Snakefile and the command line build paths and choices from, importable without torch.

Why a module of its own: the Snakefile is parsed on every ``snakemake`` call, dry runs included, and the CLI
parses its arguments before any model is loaded. Importing the registries themselves would pull in torch,
OpenCV and pandas for a handful of strings. The registries check that they agree with these names (tested).
"""

import re

# models.registry.ARCHITECTURES' keys and display names, in the tables' row order
EXTRACTORS = ("superpoint", "silk", "disk")
EXTRACTOR_DISPLAY_NAMES = {"superpoint": "SuperPoint", "silk": "SiLK", "disk": "DISK"}
EXTRACTOR_SHORT_NAMES = EXTRACTOR_DISPLAY_NAMES | {"superpoint": "SP"}  # the paper's inference-time "SP+MNN"
# Those the workflow trains itself when no weights are given (train.image_extractor); DISK's are bundled
TRAINABLE_EXTRACTORS = ("superpoint", "silk")

# models.reconstruction.RECONSTRUCTION_METHODS' keys and display names
BASELINES = ("e2vid_plus", "hypere2vid", "firenet")
BASELINE_DISPLAY_NAMES = {"e2vid_plus": "E2VID+", "hypere2vid": "HyperE2VID", "firenet": "FireNet"}
TRAINABLE_BASELINES = ("e2vid_plus", "hypere2vid")  # FireNet runs with its official weights only

# models.matcher_io.INITS: how a LightGlue matcher file came to be (its file-name slug) -> its table label.
# "released" is an official checkpoint as it was published, not trained here: the sanity anchor of the
# trained ones. Only "scratch" and "finetune" are trainings (TRAINED_LIGHTGLUE_INITS).
LIGHTGLUE_INITS = {"scratch": "LG (f.s.)", "finetune": "LG (f.t.)", "released": "LG (released)"}
TRAINED_LIGHTGLUE_INITS = ("scratch", "finetune")

# The Event Camera Dataset's text files in each sequence folder; beside them: images/*.png
EC_TEXT_FILES = ("events.txt", "images.txt", "groundtruth.txt", "calib.txt")


def scene_of(sequence: str) -> str:
    """MVSEC names sequences ``{scene}{n}``: indoor_flying4 belongs to the indoor_flying calibration."""
    return re.sub(r"\d+$", "", sequence)


# The environment variable naming the jobs' fork server's socket (einexus.worker), read by every command
WORKER_ENV_VAR = "EINEXUS_WORKER"
PRESET_ENV_VAR = "EINEXUS_PRESET"  # the run's scale preset, set by common.smk for every job

# The methods, as the tables and MLflow name them: the frame extractor on the frames, the distilled student on
# the events, and the frozen frame extractor on an event-count image
IMAGE_IMAGE, OURS, TEACHER_ON_EVENTS = "Image-Image", "Ours", "Teacher on events"
# Their slugs in file names and on the command line (a student's files: ours-{student}; a baseline's: its key)
METHOD_SLUGS = {"image-image": IMAGE_IMAGE, "teacher-events": TEACHER_ON_EVENTS, "ours": OURS}

# The event representations a student reads (einexus.events.REPRESENTATIONS), in the paper's order (Table 4)
REPRESENTATION_NAMES = ("voxel", "stack", "time_surface")

# The distillation's training precisions (einexus.train.precision): float32, or bfloat16 autocast
PRECISIONS = ("float32", "bfloat16")
