# Settings of every run, loaded by Snakemake itself: it reads profiles/default beside the Snakefile unless
# told --workflow-profile none. The profiles of workflow/profiles/ (--profile) add to it.
# After Ctrl-C or a killed run, the same command reruns the jobs that were cut off (a killed run's lock is
# cleared by the Snakefile, einexus.run_lock), and an interrupted training resumes from its checkpoint.
rerun-incomplete: true
