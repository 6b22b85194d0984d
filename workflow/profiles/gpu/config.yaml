# One machine with a CUDA GPU, at the paper's scale: .venv/bin/snakemake --profile workflow/profiles/gpu
# A --config on the command line replaces this whole list, so repeat both entries there when adding one.
config:
  - preset=paper
  # cuda rather than auto: a job that finds no GPU fails instead of training on the CPU for days
  - "extractors={device: cuda}"
cores: all
# One GPU job at a time on the card; CPU-only jobs fill the other cores.
resources:
  gpu: 1
set-resources:
  image_extractor: {gpu: 1}
  table_inference_time: {gpu: 1}
printshellcmds: true
