# Training budget used by scripts/run_benchmarks.py for STAGE and the structure-blind baseline
# (TrainConfig fields; map, seed, structure_blind/ablation and team size are set per configuration).
# --train-updates / --train-minutes / --train-batch on the command line override updates /
# max_minutes / batch_episodes. Periodic greedy evaluations are kept small: on a 60-70 node map
# one evaluation of 100 episodes costs about as much as one update.
#
# The budget is wall time (max_minutes): 3 minutes per policy lets the 32 trainings of the benchmark
# (STAGE 3 seeds + structure-blind 1 seed, 2 maps x 4 team sizes) finish in about an hour on the
# 2-core machine, two at a time. That is 10-35 updates (N = 5 ... 2), far from convergence on a
# 60-70 node map; so both learned methods start by imitating the optimistic planner (the
# `imitation` flag, DAgger-style on their own rollouts) and then continue with STAGE's policy
# gradient -- the same recipe for both, so the comparison between them stays fair.
updates: 300
batch_episodes: 64
max_minutes: 3.0
eval_every: 5
eval_episodes: 100
threads: 1
imitation: optimistic     # cross-entropy to the optimistic planner's action in every visited state ...
imitation_updates: 12     # ... decaying linearly to 0 over the first 12 updates
imitation_steps: 3        # plus 3 cross-entropy-only minibatch steps (512 rows) per update meanwhile
