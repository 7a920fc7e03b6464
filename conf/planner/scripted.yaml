# Scripted baseline: pick each key particle, carry it above its goal position, release.
_target_: kp_warp.pipeline.PlannerSpec
name: scripted
candidates: key
budget:
  rope: {population: 1, elites: 1}
  cloth: {population: 1, elites: 1}
cem:
  _target_: kp_warp.planners.CEMConfig
  population: 2
  elites: 1
  iterations: ${oc.select:planner.budget.${task.kind}.iterations,1}   # unused (the policy does not iterate); follows a preset's budget like the CEM planners'
simplify: {}
