# CEM over the key particles (CEM(Simple)); the rest is base/cem.yaml.
defaults:
  - base/cem@_here_
  - _self_

name: cem_simple
candidates: key
