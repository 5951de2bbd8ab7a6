"""The recipe's last stage, lookahead distillation (stage_planner.learning.distill): what it keeps,
that it is deterministic, that ``stage-train`` with it equals training then distilling the
checkpoint, and how the benchmark distils, reuses and adopts distillations."""
import json
import os

import pytest
import torch
from in_process import load_script, main_in_process

from topo_map.loader import ScenarioOverrides, load_map

from stage_planner.learning.checkpoint import file_sha256, load_checkpoint, read_card
from stage_planner.learning.distill import card_block, distill, distill_settings
from stage_planner.learning.train_config import TrainConfig

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
P05 = os.path.join(REPO, 'policies', 'simple_case', 'p05.pt')
TINY = {'distill_rounds': 2, 'distill_demo_episodes': 8, 'distill_steps': 3, 'distill_val_episodes': 40,
        'distill_samples': 2, 'distill_lr': 1e-3}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _p05():
    """The shipped simple-case policy, its map and its training config with TINY distillation settings."""
    topo = load_map('simple_case', ScenarioOverrides(horizon=20))
    actor, card = load_checkpoint(P05, topo)
    trained = TrainConfig.from_card(card)
    return topo, TrainConfig.from_dict({'horizon': 20, **TINY}, trained).validate(), actor


def test_distill_keeps_the_best_validated_round_and_is_deterministic():
    topo, cfg, actor = _p05()
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    runs = [distill(cfg, topo, actor) for _ in range(2)]
    r = runs[0]
    assert [c['round'] for c in r['curve']] == [0, 1, 2] and 0 < r['curve'][1]['rows'] < r['curve'][2]['rows']
    vals = [c['val'] for c in r['curve']]
    assert r['kept_round'] == min(range(3), key=lambda k: (vals[k], k))
    assert _same(r['state_dict'], runs[1]['state_dict']) and vals == [c['val'] for c in runs[1]['curve']]
    assert _same(actor.state_dict(), before)                  # the trained actor itself is left as it was
    if r['kept_round'] == 0:
        assert _same(r['state_dict'], before)
    block = card_block(cfg, r, 'ab' * 32)
    assert block['settings'] == distill_settings(cfg) and block['source_sha256'] == 'ab' * 32
    assert set(block['settings']) == {f for f in cfg.to_dict() if f.startswith('distill_')} | {'imitation_rows'}


def test_distill_without_rounds_returns_the_trained_actor():
    topo, cfg, actor = _p05()
    r = distill(TrainConfig.from_dict({'distill_rounds': 0}, cfg), topo, actor)
    assert r['kept_round'] == 0 and len(r['curve']) == 1 and _same(r['state_dict'], actor.state_dict())


TRAIN = ['--map', 'simple_case', '--horizon', '20', '--config',
         os.path.join(REPO, 'ros2_ws', 'src', 'stage_planner', 'config', 'bench_train.yaml'), '--updates', '2',
         '--batch-episodes', '4', '--eval-every', '1', '--eval-episodes', '10', '--final-eval-episodes', '20',
         '--distill-demo-episodes', '4', '--distill-steps', '2', '--distill-val-episodes', '20', '--distill-samples', '2',
         '--distill-lr', '1e-3', '--no-progress']


@pytest.mark.slow
def test_stage_train_with_distillation_equals_training_then_distilling_the_checkpoint(tmp_path):
    from stage_planner.cli import train as train_cli
    both, pg = str(tmp_path / 'both.pt'), str(tmp_path / 'pg.pt')
    r = main_in_process(train_cli.main, TRAIN + ['--distill-rounds', '2', '--out', both])
    assert r.returncode == 0, r.stderr[-2000:]
    assert 'distill round 2' in r.stderr
    r = main_in_process(train_cli.main, TRAIN + ['--distill-rounds', '0', '--out', pg])
    assert r.returncode == 0 and 'distill round' not in r.stderr
    card, pg_card = read_card(both), read_card(pg)
    assert 'distill' not in pg_card and card['distill']['settings']['distill_rounds'] == 2
    no_wall = lambda curve: [{k: v for k, v in c.items() if k != 'wall_s'} for c in curve]
    assert no_wall(card['curve']) == no_wall(pg_card['curve'])          # the same policy gradient
    topo = load_map('simple_case', ScenarioOverrides(horizon=20))
    cfg = TrainConfig.from_dict({**pg_card['train_config'], 'distill_rounds': 2})
    res = distill(cfg, topo, load_checkpoint(pg, topo)[0])
    assert _same(res['state_dict'], load_checkpoint(both, topo)[0].state_dict())
    assert [c['val'] for c in res['curve']] == [c['val'] for c in card['distill']['curve']]
    assert res['kept_round'] == card['distill']['kept_round']
    # stage-distill on the checkpoint writes that same policy, with the same card evaluation
    from stage_planner.cli import distill as distill_cli
    after = str(tmp_path / 'after.pt')
    r = main_in_process(distill_cli.main, ['--policy', pg, '--out', after, '--distill-rounds', '2',
                                           *TRAIN[TRAIN.index('--distill-demo-episodes'):-1]])
    assert r.returncode == 0, r.stderr[-2000:]
    assert _same(load_checkpoint(after, topo)[0].state_dict(), load_checkpoint(both, topo)[0].state_dict())
    ac = read_card(after)
    assert {k: v for k, v in ac['eval'].items() if k != 'command'} == \
        {k: v for k, v in card['eval'].items() if k != 'command'}
    assert ac['eval']['command'] == card['eval']['command'].replace(both, after)
    assert ac['distill']['source_sha256'] == file_sha256(pg) and ac['policy_gradient']['checkpoint'] == 'pg.pt'


def _yaml(path, **over):
    base = os.path.join(REPO, 'ros2_ws', 'src', 'stage_planner', 'config', 'bench_train.yaml')
    text = open(base).read() + ''.join(f'\n{k}: {v}' for k, v in over.items()) + '\n'
    path.write_text(text)
    return str(path)


@pytest.mark.slow
def test_benchmark_distils_stage_keeps_the_pg_checkpoint_and_adopts_an_equal_trial(tmp_path):
    rb = load_script('run_benchmarks')
    out, pol = tmp_path / 'res', tmp_path / 'pol'
    d = {k: v for k, v in TINY.items()}
    plain = _yaml(tmp_path / 'plain.yaml')
    distilling = _yaml(tmp_path / 'distil.yaml', **d)
    common = ['--smoke', '--methods', 'stage', 'structure_blind', '--out', str(out), '--policies', str(pol)]
    # 1. a benchmark whose recipe does not distil: the policy-gradient checkpoint is the policy
    r = main_in_process(rb.main, common + ['--train-config', plain])
    assert r.returncode == 0, r.stderr[-2000:]
    final, pg = pol / 'simple_case' / 'stage_n2_s0.pt', pol / 'simple_case' / 'stage_n2_s0_pg.pt'
    pg_sha = file_sha256(str(final))
    # 2. a trial distils that checkpoint with the settings of the recipe to come
    rec = tmp_path / 'trial.json'
    t = main_in_process(load_script('trial_distill').main, [
        '--map', 'simple_case', '--num-robots', '2', '--horizon', '20', '--policy', str(final), '--rounds', '2',
        '--demo-episodes', '8', '--steps', '3', '--val-episodes', '40', '--samples', '2', '--lr', '1e-3',
        '--min-gain', '0.05', '--anchor-kl', '1.0', '--episodes', '20', '--out', str(rec)])
    assert t.returncode == 0, t.stderr[-2000:]
    # ... which the benchmark with the distilling recipe adopts (the checkpoint moves to _pg.pt) ...
    adopt = load_script('adopt_distilled')
    bad = main_in_process(adopt.main, [str(rec), '--smoke', '--policies', str(pol), '--train-config', plain])
    assert bad.returncode == 1 and 'settings differ' in bad.stderr and not pg.exists()   # another recipe: refused
    a = main_in_process(adopt.main, [str(rec), '--smoke', '--policies', str(pol), '--train-config', distilling])
    assert a.returncode == 0, a.stderr[-2000:]
    assert file_sha256(str(pg)) == pg_sha and read_card(str(final))['distill']['source_sha256'] == pg_sha
    adopted = {k: v.clone() for k, v in torch.load(str(final), weights_only=False)['state_dict'].items()}
    # 3. the distilling benchmark reuses the adopted policy; its row is evaluated again unless the
    #    kept round is the checkpoint itself (the same bytes: the row evaluated that very policy)
    r = main_in_process(rb.main, common + ['--train-config', distilling])
    same = file_sha256(str(final)) == pg_sha
    assert same == (read_card(str(final))['distill']['kept_round'] == 0)
    assert r.returncode == 0 and ('0 configuration(s) to run, 2' if same else '1 configuration(s) to run, 1') \
        in r.stderr, r.stderr[-2000:]
    row = json.loads((out / 'benchmarks_raw' / 'simple_case_n2_stage_s0.json').read_text())
    assert row['policy_sha256'] == file_sha256(str(final)) and file_sha256(str(pg)) == pg_sha
    assert not (pol / 'simple_case' / 'structure_blind_n2_s0_pg.pt').exists()    # the baseline is not distilled
    # 4. without the adopted file the benchmark distils the checkpoint itself, to the same actor
    os.remove(final)
    os.remove(str(final)[:-3] + '.json')
    r = main_in_process(rb.main, common + ['--train-config', distilling])
    assert r.returncode == 0 and '1 configuration(s) to run' in r.stderr, r.stderr[-2000:]
    assert _same(torch.load(str(final), weights_only=False)['state_dict'], adopted)
    assert json.loads((out / 'benchmarks_raw' / 'simple_case_n2_stage_s0.json').read_text())['capture_times'] == \
        row['capture_times']
    md = (out / 'benchmarks.md').read_text()
    assert 'rounds of lookahead distillation' in md and 'the structure-blind baseline is not distilled' in md


def test_adopt_refuses_a_record_of_another_checkpoint_in_one_line_and_writes_nothing(tmp_path):
    rec = tmp_path / 'rec.json'
    rec.write_text(json.dumps({'config': {'map': 'simple_case', 'policy': 'policies/simple_case/p05.pt',
                                          'num_robots': 2, 'horizon': 20}, 'curve': [], 'kept_round': 0,
                               'git_commit': 'HEAD'}))
    adopt = load_script('adopt_distilled')
    before = sorted(p for p in tmp_path.rglob('*'))
    r = main_in_process(adopt.main, [str(rec), '--smoke', '--policies', str(tmp_path / 'pol')])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and 'not a STAGE checkpoint of this benchmark' in lines[0]
    assert sorted(p for p in tmp_path.rglob('*')) == before
    r = main_in_process(adopt.main, [str(rec), '--bogus'])
    assert r.returncode == 2 and 'unrecognized arguments: --bogus' in r.stderr


def _distill_cli(args):
    from stage_planner.cli import distill as distill_cli
    return main_in_process(distill_cli.main, args)


@pytest.fixture
def distilled_card(tmp_path):
    """A copy of the simple-case policy whose card says it is distilled already."""
    import shutil
    pt = tmp_path / 'done.pt'
    shutil.copy(P05, pt)
    card = json.load(open(P05[:-3] + '.json'))
    (tmp_path / 'done.json').write_text(json.dumps(dict(card, distill={'kept_round': 1})))
    return str(pt)


@pytest.mark.parametrize('args, words', [
    (['--policy', 'nowhere.pt'], 'nowhere.pt does not exist'),
    (['--policy', 'policies/simple_case/p05.json'], '--policy must end in .pt'),
    (['--policy', P05, '--distill-rounds', '0'], 'distill_rounds must be >= 1 for stage-distill'),
    (['--policy', P05, '--distill-lr', '-1'], 'distill_lr must be > 0'),
    (['--policy', P05, '--map', 'office'], 'trained for map'),
    (['--policy', P05, '--map', 'no_such_map'], 'no_such_map'),
    (['--policy', P05, '--horizon', '0'], 'horizon'),
    (['--policy', P05, '--config', '/nonexistent.yaml'], 'cannot read'),
    (['--policy', P05, '--distill-steps', 'many'], '--distill-steps'),
])
def test_stage_distill_bad_input_is_one_line_and_writes_nothing(tmp_path, args, words):
    out = tmp_path / 'out.pt'
    r = _distill_cli(args + ['--out', str(out)])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and words in lines[0], r.stderr
    assert not os.listdir(tmp_path)


def test_stage_distill_refuses_its_own_input_and_a_distilled_checkpoint(tmp_path, distilled_card):
    before = sorted(os.listdir(tmp_path))
    for args, words in ((['--policy', distilled_card, '--out', distilled_card], '--out must not be --policy'),
                        (['--policy', distilled_card, '--out', str(tmp_path / 'again.pt')], 'is distilled already'),
                        (['--policy', P05, '--out', str(tmp_path / 'no' / 'x.pt')], 'does not exist')):
        r = _distill_cli(args)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and words in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.slow
def test_seed_trials_adds_the_distillation_to_seeds_trained_before_the_config_distilled(tmp_path):
    seed_trials = load_script('seed_trials')
    tiny = {'updates': 2, 'batch_episodes': 4, 'eval_every': 1, 'eval_episodes': 10, 'final_eval_episodes': 20}
    plain = _yaml(tmp_path / 'plain.yaml', **tiny)
    distilling = _yaml(tmp_path / 'distil.yaml', **tiny, **TINY)
    other = _yaml(tmp_path / 'other.yaml', **dict(tiny, updates=3), **TINY)
    out = tmp_path / 'trial'
    args = ['--map', 'simple_case', '--horizon', '20', '--seeds', '0', '--out', str(out)]
    r = main_in_process(seed_trials.main, ['--config', plain] + args)
    assert r.returncode == 0 and 'not distilled' in (out / 'README.md').read_text(), r.stdout
    sha = file_sha256(str(out / 's0.pt'))
    r = main_in_process(seed_trials.main, ['--config', other] + args)        # another training: not touched
    assert 'trained with another config' in r.stdout and not (out / 's0_pg.pt').exists()
    r = main_in_process(seed_trials.main, ['--config', distilling] + args)
    assert r.returncode == 0 and 'seed 0: distilled' in r.stdout and 'exit 0' in r.stdout, r.stdout
    card = read_card(str(out / 's0.pt'))
    assert file_sha256(str(out / 's0_pg.pt')) == sha and card['distill']['source_sha256'] == sha
    assert (out / 's0_pg.log').exists() and 'stage-distill: wrote' in (out / 's0.log').read_text()
    md = (out / 'README.md').read_text()
    assert 'by `stage-distill --config' in md and 'not distilled' not in md
    r = main_in_process(seed_trials.main, ['--config', distilling] + args)   # done: nothing more
    assert 'seed 0: done already' in r.stdout and file_sha256(str(out / 's0_pg.pt')) == sha


def test_tabulate_distill_averages_the_seeds_of_a_configuration(tmp_path):
    recs = [os.path.join(REPO, 'results', 'learner_trials', f'distill_office_n5_s{s}_g005_kl1.json') for s in range(3)]
    out = tmp_path / 't.md'
    r = main_in_process(load_script('tabulate_distill').main, recs + [recs[0][:-5] + '_actor.json', '--out', str(out)])
    assert r.returncode == 0, r.stderr
    after = [json.load(open(p))['distilled']['mean'] for p in recs]
    before = [json.load(open(p))['base']['mean'] for p in recs]
    row = next(l for l in out.read_text().splitlines() if l.startswith('| office | 5 | 3 |'))
    assert row.split(' | ')[3:5] == [f'{sum(before) / 3:.2f}', f'{sum(after) / 3:.2f}']
    assert main_in_process(load_script('tabulate_distill').main, [str(tmp_path / 'none.json')]).returncode == 2
