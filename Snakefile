# einexus: the EI-Nexus reproducibility workflow. Rules live in workflow/rules/, one file per stage; each
# calls one `einexus` subcommand. The main target:  snakemake --cores 2 results/table_rpe.csv
import sys

from snakemake.utils import min_version

from einexus.job_errors import failure_report
from einexus.run_lock import clear_stale_lock, record_owner, release_owner
from einexus.worker import start_worker, stop_worker

min_version("9.0")


configfile: "config.yaml"


# A run killed with SIGKILL left its lock: the same command continues it (einexus.run_lock).
if workflow.local_exec and (cleared := clear_stale_lock()):
    print(cleared, file=sys.stderr)


include: "workflow/rules/common.smk"
include: "workflow/rules/data.smk"
include: "workflow/rules/ec.smk"
include: "workflow/rules/benchmark.smk"
include: "workflow/rules/extractors.smk"
include: "workflow/rules/lfd.smk"
include: "workflow/rules/lfd_curve.smk"
include: "workflow/rules/evaluate.smk"
include: "workflow/rules/diagnostics.smk"
include: "workflow/rules/lightglue.smk"
include: "workflow/rules/baselines.smk"
include: "workflow/rules/ec_evaluate.smk"
include: "workflow/rules/rig.smk"
include: "workflow/rules/tables.smk"


onstart:
    # The MLflow store and its experiments are created here, once, in the main process: parallel jobs
    # would race in the schema migration of a fresh sqlite database.
    shell("mkdir -p logs && einexus mlflow-init --artifact-root {MLFLOW_ARTIFACTS} > logs/mlflow_init.log 2>&1")
    # execution.worker: local jobs fork from one process that has imported torch and MLflow (einexus.worker);
    # those that start before it is ready run on their own
    if CFG["execution"]["worker"] and workflow.local_exec:
        start_worker("logs/worker.log")
    record_owner()


onsuccess:
    stop_worker()
    release_owner()


onerror:
    stop_worker()
    release_owner()
    # the failed jobs' own one-line errors, last on the console (einexus.job_errors)
    for line in failure_report(log if isinstance(log, list) else [log]):
        print(line, file=sys.stderr)


rule all:
    input:
        MVSEC_PAIRS,
        "results/figure_benchmark_pairs.png",
        [f"results/{name}.csv" for name in TABLES],
        "results/claims.csv",
        "results/figure_temporal.csv",
        "results/figure_matches.png",
        "results/figure_reconstructions.png",
        "results/figure_nms_topk.csv",
        "results/figure_lightglue_steps.csv",
        "results/figure_lfd_steps.csv",
        "results/table_inference_time.csv",
        [f"results/extractors/{e}_homography.csv" for e in EXTRACTORS],
        [f"results/diagnostics_{e}.md" for e in DIAGNOSED_EXTRACTORS],
    default_target: True
