"""kp-warp: goal-conditioned action space reduction for rope and cloth manipulation,
planned over batched NVIDIA Warp rollouts.

Stages, each a subpackage that imports only from the ones before it:

    kp_warp.sim       the object: Model / State / Control, solver, batched rollouts, gradients
    kp_warp.simplify  goal -> simplified model -> key particles (paper Sec. III, Alg. 1)
    kp_warp.tasks     the six tasks: start states, subgoals, and the one metric module
    kp_warp.planners  CEM (Simple / Original / Random), scripted, gradient refinement
    kp_warp.pipeline  per subgoal: simplify -> plan -> execute (paper Sec. III-D)
    kp_warp.robot     plan -> Franka Panda joint trajectory (pytorch-kinematics)
"""

__version__ = "0.1.0"
