# python -m experiments.panda run_dir=PATH [robot.table.object_size_m=0.3] [synthetic=diagonal]
defaults:
  - robot: panda
  - override hydra/job_logging: stdout
  - _self_

run_dir: ???        # a finished run of experiments.run (holds plan.npz); outputs go here
synthetic: null     # diagonal | side: use a synthetic cloth plan instead of run_dir's plan.npz

hydra:
  job:
    chdir: false
  output_subdir: null   # leave the run's own .hydra/ alone
  run:
    dir: ${run_dir}
