# What docs/results/sweep.csv cannot know about the sweep that made it, written by hand and
# read by `python -m experiments.make_results` (RESULTS.md shows it, marked as hand-written).
# The snapshot table's seeds, costs and layer orders are not written here: make_results
# computes them from the table.

# The machine of the runs in the sweep directory (its sweep.json); used when the directory
# with that log is not here.
machine: >-
  Intel(R) Xeon(R) Processor, 2 cores (shared with other work while the sweep ran), 2 runs in
  parallel, each on one rollout thread (`workers=1`) when more than one ran at a time; the
  carried rows' times were measured on earlier machines, under other work

# How each task's rows were made: the command, its wall time, what else holds for them.
rows:
  rope_straighten, rope_fold:
    - "`python -m experiments.sweep sweep=s17 tasks=rope_straighten,rope_fold`, 7.6 min, with the paper's rope budget and sampler"
    - "every mean equals that of the page made at ad942e9 (`git show ad942e9:RESULTS.md`) to the digit"
  cloth_diagonal_fold:
    - "`python -m experiments.sweep sweep=diag_warm tasks=cloth_diagonal_fold planners=cem_simple,cem_original,cem_random planner.warm_start=scripted`, 86 min for the 30 CEM runs; the scripted rows were run with them"
    - "the warm start from the scripted policy over each arm's own candidates is the preset's default, so `python -m experiments.sweep sweep=s17 tasks=cloth_diagonal_fold` makes the same runs"
    - the 6 runs at b98ff9c and those at a4a061e are bit-identical (vectorised springs)
  cloth_side_fold:
    - "`python -m experiments.sweep sweep=s17 tasks=cloth_side_fold planners=cem_simple,cem_original,cem_random planner.warm_start=scripted`, 84 min for the 30 CEM runs, then `planners=scripted`"
  cloth_reflective_fold:
    - "`python -m experiments.sweep sweep=s17 tasks=cloth_reflective_fold`, 3.4 h for the 30 CEM runs, 9-25 min a run"
    - the changes of ac71417 since the side-fold rows leave a cloth rollout bit-identical
  cloth_underneath_fold:
    - "seeds 0-3: 2 h 3 min for those 16 runs, beside other work"
    - "seeds 4-9: `python -m experiments.sweep sweep=s17 tasks=cloth_underneath_fold seeds=4,5,6,7,8,9` on a fresh clone, 121.2 min for those 24 runs, 12-20 min a CEM run"
    - "45ea49d reproduces a 0540b5d run exactly (scripted seeds 0 and 3: same config hash and final cost)"
  all:
    - "the carried rows come from the previous docs/results/sweep.csv (`python -m experiments.aggregate dir=sweeps/s17 keep=docs/results/sweep.csv`); a row keeps the commit that made it"
    - "the median runs of the carried rows were re-run into sweeps/s17 at 45ea49d for the snapshot figure (all but the reflective fold's CEM(Random), a 25-minute run): each gave the same config hash and the same final cost to the 8 digits the table keeps, across the five code versions that made them"

# The two figures drawn from each run's plan.npz, which a clone without the run directories
# cannot redraw: which runs they show.
plan_figures: >-
  Drawn from the 44 runs whose directories sweeps/s17 holds (every task, seeds 0, 2-9); the
  other 196 rows come from an earlier table, without plan.npz.

# What the median snapshots show (docs/figures/sweep_plan_snapshots.png, from above and from
# the side), per task and planner.
snapshots:
  rope_straighten:
    cem_simple: a straight rope
    cem_original: a straight rope
    cem_random: a straight rope
    scripted: one end carried 0.33 m, the other left in place, the horizon spent
  rope_fold:
    cem_simple: the crossed triangle on the goal
    cem_original: a crossed triangle skewed off the goal
    cem_random: a crossed triangle skewed off the goal
    scripted: the rope shifted along x and not folded
  cloth_diagonal_fold:
    cem_simple: the goal's triangle, its layers stacked as the goal's; one wrinkle about 25 mm high where the flap's corner region bunches
    cem_original: the triangle's outline with the flap crumpled, a ridge up to 43 mm by the right edge, the flap short of the lower-right corner
    cem_random: the flap over but skewed, its tip short of the far corner, crumpled up to 50 mm
    scripted: a triangle with its left tip turned up
  cloth_side_fold:
    cem_simple: the left half laid over the right in order, its folded edge bunched into a ridge up to 50 mm high about 0.1 m short of the far edge, as in all ten CEM(Simple) runs
    cem_original: its scripted start unchanged; the left edge's middle dragged 0.16 m past the right edge, the corners trailing, the cloth shifted 0.1 m right and bunched up to 60 mm
    cem_random: a crumpled ridge over the middle
    scripted: one corner carried over, the other short, the cloth skewed
  cloth_reflective_fold:
    cem_simple: the three-layer strip over the goal's band, its top layer's free edge about 0.02 m short of the fold line, the left fold bowed; layers at 5, 20 and 30-40 mm, one ridge to 65 mm
    cem_original: the stack 0.09 m right of the goal's band, crumpled to 75 mm, its layers mixed
    cem_random: "no panel (sweeps/s17 lacks this run's directory); the run itself: the strip on the band at the top and skewed right below, crumpled to 70 mm"
    scripted: the strip's outline with wavy edges, the layers mixed up to 55 mm
  cloth_underneath_fold:
    cem_simple: a flat three-layer stack on the goal's band at 5, 15 and 25 mm, in the reflective fold's order
    cem_original: the stack shifted about 0.08 m right of the band, crumpled into a heap up to 82 mm at its upper end
    cem_random: the stack on the band at the top, its lower half crumpled into ridges up to 55 mm
    scripted: a skewed strip bunched up to 73 mm, its edge past the fold line

# What the runs show beyond the tables, per task (shown under the task's planner comparison)
# and for the reachable-bound table (reachable_bound).
findings:
  reachable_bound:
    - On the three-layer tasks each settled goal scores 0.5-0.7% of the side below the 5% bar.
  rope_straighten:
    - The metric scores only the rope's end-to-end distance, so its direction is free.
  cloth_diagonal_fold:
    - "From mean 0 at 1500 rollouts (rows kept in sweeps/s17_diag15_rows, outside the repository), CEM(Simple) reaches 0.0236 m on average and folds 7 of 10 seeds."
  cloth_side_fold:
    - "From mean 0 every arm misses the side fold (seed 0: CEM(Simple) 0.194 m, CEM(Original) 0.177 m), so the cloth rows start from the scripted policy (docs/planners.md)."
    - "With that warm start a CEM plan is never worse than the scripted plan over its own candidates, so a cloth task's 'planner beats the scripted policy' verdict is partly by construction: CEM(Simple)'s mean is the scripted start improved by CEM."
    - "CEM(Simple) ends at 5.4-9.5% of the side in all ten seeds. The one side fold under 5% is CEM(Random) seed 1 (0.0296 m, layer order 0.99): it carried left-edge particles 8 and 37 rows down (320 and 1482), not corners."
    - "The hand-made plans agree: carrying the corners alone ends at 11% of the side and CEM from there over the six key particles at 5.7%, while carrying the edge's middle first reaches the side fold's reachable bound. So CEM(Simple)'s misses are the key particles' action space at T = 15, not the physics or the metric."
  cloth_reflective_fold:
    - "No reflective run folds: the side subgoal it starts from already ends above 5% of the side for CEM(Simple) (the side fold's misses), and the second subgoal cannot undo a bunched first layer."
  cloth_underneath_fold:
    - "No underneath run folds: CEM(Simple) ends at 12.7-15.8% of the side in nine seeds and 24.5% in seed 6, layer order at most 0.12; over all arms the layer order is at most 0.51."
    - "Every run ends with the outer quarter on top of the layer it should lie under: the paper's chain goes through the reflective goal, whose top layer the last subgoal must move under the one below it. The settled reflective goal itself scores 0.087 m (14.1% of the side) on the underneath metric, where CEM(Simple) ends."
    - "Its reachable bound comes from `task.chain=tuck` (a quarter fold, then that stack flipped under; docs/planners.md): over seeds 0-2 CEM(Simple) there ends at 8.9-11.2% of the side with layer order 0.95-0.99, still above the 5% bar."
