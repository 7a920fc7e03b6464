# @package hydra.launcher
# Slurm through Hydra's submitit launcher: one Slurm job per run (an array job per sweep).
# Optional extra, not installed by default:  pip install hydra-submitit-launcher
#
#   python -m experiments.sweep launcher=slurm cpus=4 hydra.launcher.partition=cpu
#   # or by hand:
#   python -m experiments.sweep_job --multirun hydra/launcher=slurm \
#       hydra.sweep.dir=sweeps/default seed=0,1,2,3,4,5,6,7,8,9 task=rope_fold,... planner=... \
#       preset=sweep workers=4 hydra.launcher.cpus_per_task=4
#
# The sweep dir must be on a file system that the compute nodes share. The driver waits
# for every job (run it in tmux / nohup on the login node); re-running the same command
# resumes, as with joblib. Every key below is a submitit_slurm option; override any of
# them on the command line as hydra.launcher.KEY=VALUE.
defaults:
  - submitit_slurm
  - _self_

timeout_min: 120          # per run; paper-scale cloth runs need hours on CPU, use device=cuda
cpus_per_task: 4          # = workers (rollout threads) of each run
gpus_per_node: null       # e.g. 1 with device=cuda
tasks_per_node: 1
mem_gb: 8
nodes: 1
name: kp_warp_${hydra.job.name}
partition: null           # your cluster's partition
qos: null
account: null
constraint: null
array_parallelism: 64     # how many runs Slurm runs at once
setup: null               # e.g. ["source /path/to/venv/bin/activate"]
additional_parameters: {}
