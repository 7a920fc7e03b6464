# python -m experiments.simplify goal_file=PATH [threshold=...]   (one goal npz)
# python -m experiments.simplify goal=all                         (Fig. 4: the six task goals)
goal_file: null          # npz: rest_q (N,3), goal_q (N,3) or goal_points (M,3) (a cloth's cloud), optional faces (F,3) int (none = rope)
goal: null               # instead of goal_file: rope_straight | rope_fold | diagonal | side | reflective | underneath | all
threshold: null          # null = default: rope 0.005 m (Eq. 3); cloth 0.03 x size, and the layer gap on the goal's side (Hausdorff)
max_elements: 32         # largest N_S tried (rope corners / cloth triangles)
stop_on_flat: true       # rope: also stop when the error curve flattens (as the authors did)
geodesic_min_dist: 0.05  # m, least rest-mesh distance between key particles
seed: 0
n_samples: null          # rope only: null = 40 (N_E of Eq. 3); the cloth error is exact, no samples
one_sided: false         # cloth: one-sided Eq. 4 instead of symmetric Hausdorff
simplifier: qem          # qem (ours) | pymeshlab (optional, if installed)
y_scale: 4.0             # vertical exaggeration in the cloth figures (paper Fig. 4 does the same)

hydra:
  job:
    chdir: false
  run:
    dir: outputs/simplify/${now:%Y-%m-%d_%H-%M-%S}
