#!/usr/bin/env python3
"""Writes README.md here: one row per trial model card (written by stage-train) in this folder.

Each trial was `stage-train --map simple_case --passable-prob P [--seed S] --config <trial>.yaml
--out /tmp/.../<card>.pt --no-progress` on the 2-core machine (the checkpoints are not kept: the
cards hold the full TrainConfig, machine, curve and the 10,000-episode evaluation).
    python results/simple_case_p05_trials/summarize.py
"""
import glob
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
WHAT = {  # card -> (config file, the one change tried)
    'p05_s1': ('previous_train_simple_case.yaml', 'seed 1'),
    'p05_s2': ('previous_train_simple_case.yaml', 'seed 2'),
    'p05_ef08': ('ef08.yaml', 'exploring starts in 80 % of the episodes'),
    'p05_fol': ('fol.yaml', 'explore_learn_followers (CPU shared with the benchmark)'),
    'p05_fol08': ('fol08.yaml', '+ exploring starts in 80 % (CPU shared)'),
    'p05_fol08jm': ('fol08jm.yaml', '+ critic_target joint_max (CPU shared)'),
    'p05_A': ('A.yaml', 'fol08 + joint_max + one-step TD'),
    'p05_B': ('B.yaml', 'A + prefixes up to 12 steps'),
    'p05_C': ('C.yaml', 'fol08 + batch 128'),
    'p05_D': ('D.yaml', 'fol08 + beta_start 1.0 (now config/train_simple_case.yaml)'),
    'p07_s1': ('D.yaml (= current config)', 'p = 0.7, seed 1, at 67a653d (re-trained at 61eb05d: identical curve '
                                            "and evaluation; Table I's 2,000 episodes give this policy 4.181)"),
    'p07_s0': ('config/train_simple_case.yaml', 'p = 0.7, seed 0 (the previously committed p07.pt)'),
    'p07_s2': ('config/train_simple_case.yaml', 'p = 0.7, seed 2 (now policies/simple_case/p07.pt)'),
    'p07_s3': ('config/train_simple_case.yaml', 'p = 0.7, seed 3'),
    'p07_s4': ('config/train_simple_case.yaml', 'p = 0.7, seed 4'),
    'p07_noinfo': ('noinfo.yaml', 'p = 0.7, lambda_info 0 (no information reward)'),
    'p07_ann075': ('ann075.yaml', 'p = 0.7, anneal_fraction 0.75 (75 updates at the final beta)'),
    'p07_cur03': ('cur03.yaml', 'p = 0.7, passability curriculum from 0.3 over 90 % of the updates'),
}


def main() -> None:
    rows = ['| card | config | change | p | seed | updates | wall s | mean capture time (10,000 ep) | exact |',
            '|---|---|---|---|---|---|---|---|---|']
    for path in sorted(glob.glob(os.path.join(HERE, '*.json'))):
        name = os.path.basename(path)[:-5]
        with open(path) as f:
            c = json.load(f)
        cfg, what = WHAT.get(name, ('?', '?'))
        e = c['eval']
        rows.append(f'| {name}.json | {cfg} | {what} | {c["train_config"]["passable_prob"]} | {c["seed"]} | '
                    f'{c["updates_run"]} | {c["wall_time_s"]:.0f} | {e["mean_capture_time"]:.3f} ± {e["ci95"]:.3f} | '
                    f'{e["exact_optimum"]:.3f} |')
    m = c['machine']
    text = ['# simple_case trials at p = 0.5 (2026-12-14) and p = 0.7 (2026-12-14/15)', '',
            f'Machine: {m["nproc"]} cores, {m["cpu_model"]}, torch {m["torch"]}, 1 thread per run, two runs at a '
            'time. Not in the table: actor lr 1e-4 (`lr1e4.yaml`), stopped by hand at update 160 with the '
            'greedy policy at 6.149 (`p05_lr1e4.log`).', ''] + rows + [
            '', 'Written by `python results/simple_case_p05_trials/summarize.py` from the cards in this folder.']
    with open(os.path.join(HERE, 'README.md'), 'w') as f:
        f.write('\n'.join(text) + '\n')


if __name__ == '__main__':
    main()
