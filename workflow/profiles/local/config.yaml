# One machine, two cores (the README's commands): .venv/bin/snakemake --profile workflow/profiles/local
cores: 2
printshellcmds: true
