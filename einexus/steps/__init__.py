"""One function per Snakemake rule: call the package, write outputs atomically, log one MLflow run."""
