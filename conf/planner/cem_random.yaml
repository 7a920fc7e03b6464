# CEM over randomly chosen particles (CEM(Random)); the rest is base/cem.yaml.
defaults:
  - base/cem@_here_
  - _self_

name: cem_random
candidates: random
