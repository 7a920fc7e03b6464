# CEM over the key particles, plus a few Adam steps on the best elites' deltas per iteration
# (gradients through the batched rollout with wp.Tape; kp_warp/planners/grad.py); the rest
# is base/cem.yaml.
defaults:
  - base/cem@_here_
  - _self_

name: cem_grad
candidates: key
refine:
  elites: 4          # refined per iteration
  steps: 5           # Adam steps each
  lr: 0.05           # in normalised action units
