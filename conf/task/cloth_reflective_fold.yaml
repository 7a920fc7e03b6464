# docs/paper.md task: cloth reflective fold. 100 x 100 grid, 0.00625 m spacing.
_target_: kp_warp.tasks.make_task
name: cloth_reflective_fold
kind: cloth
dim: 100
horizon: 15          # actions T per subgoal
action_repeat: 8     # sim steps per action
settle_steps: 100
material: jacobi     # jacobi (every result so far) | xpbd: one compliance at every grid (docs/sim.md)
solver: {}
