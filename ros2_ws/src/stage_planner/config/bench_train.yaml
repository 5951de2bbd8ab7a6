# Training budget used by scripts/run_benchmarks.py for STAGE and the structure-blind baseline
# (TrainConfig fields; map, seed, structure_blind/ablation and team size are set per configuration).
# --train-updates / --train-minutes on the command line override updates / max_minutes.
updates: 300
batch_episodes: 64
max_minutes: 20.0
eval_every: 20
eval_episodes: 200
threads: 1
