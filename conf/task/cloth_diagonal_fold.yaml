# docs/paper.md task: cloth diagonal fold. 90 x 90 grid, 0.00625 m spacing.
_target_: kp_warp.tasks.make_task
name: cloth_diagonal_fold
kind: cloth
dim: 90
horizon: 15          # actions T per subgoal
action_repeat: 8     # sim steps per action
settle_steps: 100
material: jacobi     # jacobi (every result so far) | xpbd: one compliance at every grid (docs/sim.md)
solver: {}
