# Settings every run wants. Snakemake does not load this folder by itself: it looks for profiles/default
# beside the Snakefile, which sits at the repository root. Pass --workflow-profile workflow/profiles/default,
# or name one of local, gpu and slurm beside it (--profile), which repeat these settings.
rerun-incomplete: true
printshellcmds: true
