# The workflow on a SLURM cluster, through snakemake-executor-plugin-slurm (pip install -e ".[cluster]").
# Run it on the login node, from the repository root on a filesystem the compute nodes share (README,
# "Profiles and running on a SLURM cluster"):
#   .venv/bin/mlflow server --backend-store-uri sqlite:///mlflow.db --host 0.0.0.0 --port 5000 \
#       --allowed-hosts "$(hostname -f):5000" &
#   export MLFLOW_TRACKING_URI=http://$(hostname -f):5000
#   .venv/bin/snakemake --profile workflow/profiles/slurm -- results/table_rpe.csv
# Every job is one sbatch job. The plugin submits with --export=ALL, so each job sees the login shell's
# environment, MLFLOW_TRACKING_URI included: without it, jobs on many nodes would share the sqlite file of
# config.yaml (mlflow.tracking_uri), whose locks a network filesystem does not honour.
executor: slurm
jobs: 50
# Outputs written on a compute node can take a while to show on the login node.
latency-wait: 60
printshellcmds: true
# Poll squeue rather than sacct: sacct needs the accounting database (slurmdbd), which many clusters do
# not run, and without it every poll fails and the run hangs. squeue lists a finished job only for
# MinJobAge seconds, so the plugin uses squeue only when MinJobAge (scontrol show config) is at least 3x
# its first polling interval (slurm-init-seconds-before-status-checks, 40 s: MinJobAge >= 120 s) and
# falls back to sacct otherwise; Slurm's default MinJobAge is 300 s.
slurm-status-command: squeue
# A job's SLURM log (.snakemake/slurm_logs/) is kept only if it fails; logs/ holds every job's own log.

# Requests per job: mem_mb (sbatch --mem), runtime in minutes (-t), cpus_per_task, gpu (--gpus).
# The sizes are for the paper preset; logs/bench/<rule>*.tsv records each job's max_rss and wall time,
# so measured values can replace them. Every rule runs one thread (`threads:`, passed as --threads), as
# on one machine, so a CPU job computes what a local run does; set-threads (with cpus_per_task) would
# speed up the CPU-bound training, but torch's threaded reductions need not round the same way.
default-resources:
  mem_mb: 4000
  runtime: 120
  cpus_per_task: 1
  # slurm_account: my_account      # where the cluster requires one (the plugin otherwise guesses)
  # slurm_partition: my_partition  # otherwise the cluster's default partition
set-resources:
  synthesize_mvsec_sequence: {mem_mb: 8000, runtime: 240}
  rectify_mvsec: {mem_mb: 8000, runtime: 60}
  mvsec_benchmark: {mem_mb: 8000, runtime: 240}
  lfd_teacher_cache: {mem_mb: 16000, runtime: 240}
  image_features: {mem_mb: 8000}
  lightglue_images: {mem_mb: 8000}
  lightglue_events: {mem_mb: 8000}
  # image_extractor and table_inference_time run on extractors.device (auto: the GPU), so they get one GPU
  # and a second core (the CUDA runtime's threads, HDF5 reads). The LFD and LightGlue steps train on the
  # CPU in this version (they read no device setting), so they ask for no GPU rather than hold an idle one.
  image_extractor: {mem_mb: 16000, runtime: 720, cpus_per_task: 2, gpu: 1}
  lfd: {mem_mb: 16000, runtime: 1440}
  lfd_curve: {mem_mb: 16000, runtime: 1440}
  lightglue_image_image: {mem_mb: 16000, runtime: 2880}
  lightglue_ours: {mem_mb: 16000, runtime: 2880}
  figure_lightglue_steps: {mem_mb: 16000, runtime: 2880}
  table_inference_time: {mem_mb: 8000, runtime: 120, cpus_per_task: 2, gpu: 1}
