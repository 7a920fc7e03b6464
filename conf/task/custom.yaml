# task=custom goal_file=PATH [start_file=PATH]: plan to any goal (experiments.simplify format).
_target_: kp_warp.tasks.make_custom_task
name: custom
kind: rope           # set from the goal file: rope without faces, cloth with
horizon: null
action_repeat: null
material: jacobi     # a cloth's: jacobi | xpbd (one compliance at every grid; docs/sim.md)
solver: {}
