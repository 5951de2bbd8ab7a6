# stage-train config for the simple use case (STAGE Fig. 1 / Table I), used for
# policies/simple_case/p03.pt, p05.pt, p07.pt:
#   stage-train --map simple_case --passable-prob 0.5 --config ros2_ws/src/stage_planner/config/train_simple_case.yaml --out policies/simple_case/p05.pt
# Keys are TrainConfig fields (stage_planner/train_config.py documents each one).
map: simple_case
updates: 300
batch_episodes: 64
max_minutes: 4.5
threads: 1
lr_actor: 0.0003   # slow actor: the critic must rank the long route before the policy commits
lr_critic: 0.001
lr_encoder: 0.001
gamma: 1.0
reward_scale: 0.1
lambda_info: 0.05
critic_steps: 2
td_lambda: 0.8
target_tau: 0.1
beta_start: 1.0            # strong early exploration: robot 2's long-route chain (nodes 5, 8, 9) must be tried often
beta_end: 0.02
anneal_fraction: 0.9
normalize_adv: true
hidden: 32
heads: 2
k_hops: 2
eval_every: 20
eval_episodes: 1000
final_eval_episodes: 10000
# ---- the tricks that get the team out of the 'robot 2 probes (3,16)' local optimum (TrainConfig documents each)
team_distance: true        # coordination features: team's expected distance to the target after each action
expected_capture: true     # Rao-Blackwellised rollouts: P(not caught) from the exact posterior instead of a sampled capture
explore_frac: 0.8          # 80 % of the episodes start with an exploring prefix ...
explore_mode: goal         # ... in which a robot walks to a random node while its teammate follows the actor
explore_max_steps: 6
explore_learn_followers: true   # ... and the teammates' own prefix actions are learned from (critic: every step)
