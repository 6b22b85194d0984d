# einexus configuration: validated against workflow/schemas/config.schema.yaml on every Snakemake run.
# `preset` picks the scale; the matching entry of `presets` overrides the base values below.
#   smoke: tests and CI, minutes.   quick: the CPU default.   paper: the paper's sizes, for a GPU.
# Change it on the command line: snakemake --cores 2 --config preset=smoke -- <target>
preset: quick
seed: 0

mlflow:
  # MLFLOW_TRACKING_URI in the environment takes precedence (a tracking server on a cluster).
  tracking_uri: sqlite:///mlflow.db
  # Artifact locations are stored as absolute paths: moving the repository breaks artifact links of
  # existing runs (their metrics and params stay readable).
  artifact_root: mlartifacts

mvsec:
  source: synthetic            # synthetic (made by the workflow) | real (downloaded MVSEC files)
  raw_dir: data/raw/mvsec
  train: [indoor_flying1, indoor_flying2, outdoor_day2]
  test: [indoor_flying4, outdoor_day1]
  # Per-sequence crops, applied by rectification: t_start/t_end in seconds from the first frame,
  # top/bottom/left/right in pixels cut from the rectified image, event_margin in seconds of events
  # kept before the first frame.
  crop: {}

synthetic:
  camera:
    width: 346
    height: 260
    rectification_deg: [0.3, -0.4, 0.1]
  duration_s: 6.0
  frame_rate: 30.0
  pose_rate: 100.0
  speed: 0.6                   # peak translation speed, m/s
  rotation_dps: 30.0           # peak rotation speed, deg/s
  num_boxes: 10
  exposure: 1.0
  gamma: 2.2
  frame_noise: 2.0             # std of 8-bit read noise
  simulator:
    contrast_pos: 0.3
    contrast_neg: 0.3
    contrast_mismatch: 0.03
    refractory_s: 0.0005
    noise_rate_hz: 0.05
    max_fraction: 0.5          # adaptive render steps: at most this fraction of a threshold per step ...
    step_quantile: 0.995       # ... for this quantile of pixels (occlusion edges jump; see simulator.py)
    min_step_s: 0.0001
    max_step_s: 0.005

benchmark:
  mvsec:
    num_pairs: 120             # the paper uses 600
    max_offset: 60             # image view j in [i, i + max_offset)
    candidate_stride: 2        # every n-th event view i is a candidate
    overlap_min: 0.4
    overlap_max: 0.8
    overlap_stride: 4          # pixel grid stride of the overlap score
    event_dt_s: 0.4
    reliability:
      max_rotation_deg: 1.0
      max_translation_deg: 1.0
      min_inlier_ratio: 0.9
      num_matches: 500
    train_pairs: 2000
    train_overlap_min: 0.3
  figure_pairs: 4

presets:
  smoke:
    mvsec:
      train: [indoor_flying1]
      test: [indoor_flying4]
    synthetic:
      camera: {width: 96, height: 72}
      duration_s: 4.0
      num_boxes: 6
    benchmark:
      mvsec:
        num_pairs: 20
        candidate_stride: 3
        overlap_stride: 4
        train_pairs: 100
  quick: {}
  paper:
    mvsec:
      train: [indoor_flying1, indoor_flying2, indoor_flying3, outdoor_day2]
      test: [indoor_flying4, outdoor_day1]
    synthetic:
      duration_s: 40.0
    benchmark:
      mvsec:
        num_pairs: 600
        candidate_stride: 1
        overlap_stride: 2
        train_pairs: 20000
