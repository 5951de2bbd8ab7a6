# stage-train config for the S30 lab demo (paper Section VI), used for policies/lab_demo/seed0..9.pt:
#   python scripts/train_lab_demo.py   (all ten seeds, every core)
#   stage-train --map lab_demo --seed S --config ros2_ws/src/stage_planner/config/train_lab_demo.yaml --out policies/lab_demo/seedS.pt
# Differs from train_simple_case.yaml (tried on seed 0, 3 min each): critic/encoder lr 3e-3, 32 episodes per update,
# beta 0.2 -> 0.02, stop after 3 min; actor lr 3e-4 and the tricks below (see train_simple_case.yaml), exploring starts in 80 % of the episodes (50 % left seeds 2 and 5 at 5.2). Keys are TrainConfig fields (stage_planner/train_config.py documents each one).
map: lab_demo
updates: 1000
batch_episodes: 32
max_minutes: 3.0
threads: 1
lr_actor: 0.0003
lr_critic: 0.003
lr_encoder: 0.003
gamma: 1.0
reward_scale: 0.1
lambda_info: 0.05
critic_steps: 2
td_lambda: 0.8
target_tau: 0.1
beta_start: 0.2
beta_end: 0.02
anneal_fraction: 0.9
normalize_adv: true
hidden: 32
heads: 2
k_hops: 2
eval_every: 10
eval_episodes: 400
final_eval_episodes: 10000
team_distance: true
expected_capture: true
explore_frac: 0.8
explore_mode: goal
explore_max_steps: 6
