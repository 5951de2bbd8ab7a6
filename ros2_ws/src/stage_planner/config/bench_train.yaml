# Training budget used by scripts/run_benchmarks.py for STAGE and the structure-blind baseline
# (TrainConfig fields; map, seed, structure_blind/ablation and team size are set per configuration).
# --train-updates / --train-minutes / --train-batch on the command line override updates /
# max_minutes / batch_episodes. Periodic greedy evaluations are kept small: on a 60-70 node map
# one evaluation of 50 episodes costs about as much as one update on 2 shared cores.
updates: 300
batch_episodes: 64
max_minutes: 20.0
eval_every: 5
eval_episodes: 50
threads: 1
