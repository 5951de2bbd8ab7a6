# Trial: office N=2, T=30: MILP demonstrations kept at constant weight (imitation: milp, no decay) + STAGE policy gradient with
# exact expected-capture returns for the random-walk target. Compare with results/benchmarks.md
# (MILP 13.43 +- 0.48, optimistic 15.77 on the same 1,000 episodes: stage-eval --seed 7 --batch 50).
map: office
updates: 300
batch_episodes: 64
max_minutes: 25.0
threads: 1
lr_actor: 0.0003
lr_critic: 0.001
lr_encoder: 0.001
beta_start: 0.3
beta_end: 0.01
team_distance: true
expected_capture: true
imitation: milp
imitation_demo_episodes: 256
imitation_updates: 100000   # ~constant weight: the cross-entropy to the MILP stays a regulariser
imitation_steps: 3
eval_every: 5
eval_episodes: 200
final_eval_episodes: 1000
