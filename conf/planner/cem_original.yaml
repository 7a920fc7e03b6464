# CEM over all particles (CEM(Original)); the rest is base/cem.yaml.
defaults:
  - base/cem@_here_
  - _self_

name: cem_original
candidates: all
