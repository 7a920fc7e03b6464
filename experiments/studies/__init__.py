"""Studies over many runs of ``experiments.run``, each cell resumable (:mod:`experiments.studies.cells`).

    python -m experiments.studies.mpc              open loop vs MPC, nominal vs mismatched, coarse planning cloths
    python -m experiments.studies.sampler          the paper's CEM sampler against iCEM's, rollouts to fold
    python -m experiments.studies.reference_plans  the best plan found per task, replayed and checked
    python -m experiments.studies.simplify_paper   Alg. 1 alone at the paper's scale
    python -m experiments.studies.key_particles_grid  the cloth goals' key particles per grid and seed
"""
