# The recommended recipe: what `stage-train --map MAP [--num-robots N] [--passable-prob P]` trains
# with when no --config is given. Keys are TrainConfig fields (stage_planner/learning/train_config.py
# documents each; the dataclass defaults are the paper's method without any of these tricks).
# Evidence for each choice: results/learner_trials/README.md.
updates: 300
batch_episodes: 64
max_minutes: 30.0
threads: 1
lr_actor: 0.0003           # slow actor: the critic must rank alternatives before the policy commits
lr_critic: 0.001
lr_encoder: 0.001
beta_start: 1.0            # strong early exploration, annealed to beta_end over 90 % of the updates
beta_end: 0.02
anneal_fraction: 0.9
eval_every: 20
eval_episodes: 1000
final_eval_episodes: 10000
team_distance: true        # the team's expected distance to the target after each action (actor and critic)
expected_capture: true     # returns without target-sampling noise: P(no capture) propagated on the true graph
explore_frac: 0.8          # exploring starts in 80 % of the episodes ...
explore_mode: goal         # ... one robot walks to a random node while its teammates follow the actor ...
explore_max_steps: 6
explore_learn_followers: true   # ... and the teammates' actions meanwhile are learned from
imitation: milp            # cross-entropy to the receding-horizon MILP's actions in its own greedy episodes ...
imitation_updates: 40      # ... decaying to 0 over the first 40 updates ...
imitation_steps: 3         # ... with 3 extra cross-entropy steps per update meanwhile
imitation_pretrain_steps: 300   # behaviour cloning of those demonstrations before the first rollout
distill_rounds: 3          # then the rollout lookahead over the kept actor is distilled back into it (3 DAgger
                           # rounds, KL-anchored to that actor; the best round on a validation list is kept)
