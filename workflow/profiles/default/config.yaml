# Loaded automatically by Snakemake (workflow/profiles/default). Cluster users: see workflow/profiles/ and
# the README once the SLURM profile lands.
rerun-incomplete: true
printshellcmds: true
