"""TrainConfig, stage-train CLI refusals, and a reduced training smoke test."""
import os
import subprocess
import sys

import pytest

from stage_planner.learning.train_config import ABLATIONS, ConfigError, TrainConfig
from stage_planner.learning import train as train_mod
from stage_planner.cli import train as train_cli


def test_ablation_flags():
    assert TrainConfig(ablation='no_bi_scale').apply_ablation().bi_scale is False
    assert TrainConfig(ablation='no_long_range').apply_ablation().long_range is False
    assert TrainConfig(ablation='no_counterfactual').apply_ablation().counterfactual is False
    c = TrainConfig(ablation='no_entropy').apply_ablation()
    assert c.entropy_reg is False and c.beta(0) == 0.0
    assert TrainConfig(ablation='structure_blind').apply_ablation().structure_blind is True
    base = TrainConfig().apply_ablation()
    assert base.bi_scale and base.long_range and base.counterfactual and base.entropy_reg
    assert set(ABLATIONS) == {'none', 'no_bi_scale', 'no_long_range', 'no_counterfactual', 'no_entropy',
                              'structure_blind'}
    with pytest.raises(ConfigError):
        TrainConfig(ablation='bogus').apply_ablation()


def test_beta_schedule():
    c = TrainConfig(updates=100, beta_start=0.5, beta_end=0.1, anneal_fraction=0.5)
    assert c.beta(0) == pytest.approx(0.5)
    assert c.beta(25) == pytest.approx(0.3)
    assert c.beta(50) == pytest.approx(0.1) == c.beta(99)
    assert TrainConfig(entropy_anneal=False, beta_start=0.2).beta(99) == 0.2


def test_yaml_loading(tmp_path):
    p = tmp_path / 'c.yaml'
    p.write_text('updates: 7\nbeta_start: 1\nbi_scale: false\n')
    c = TrainConfig.from_yaml(str(p))
    assert c.updates == 7 and c.beta_start == 1.0 and c.bi_scale is False
    for text, msg in [('bogus_field: 1\n', 'unknown field'), ('updates: many\n', 'must be a number'),
                      ('bi_scale: 3\n', 'true/false'), ('[1, 2]\n', 'mapping'), ('a: [\n', 'not valid YAML')]:
        p.write_text(text)
        with pytest.raises(ConfigError, match=msg):
            TrainConfig.from_yaml(str(p))
    with pytest.raises(ConfigError, match='cannot read'):
        TrainConfig.from_yaml(str(tmp_path / 'missing.yaml'))


def test_validate():
    with pytest.raises(ConfigError, match='passable_prob'):
        TrainConfig(passable_prob=1.5).validate()
    with pytest.raises(ConfigError, match='divisible'):
        TrainConfig(hidden=30, heads=4).validate()


@pytest.mark.parametrize('argv, words', [
    (['--map', 'no_such_map'], 'no_such_map'),
    (['--ablation', 'bogus'], 'ablation'),
    (['--passable-prob', '2'], 'passable'),
    (['--config', '/nonexistent.yaml'], 'cannot read'),
    (['--updates', '0'], 'updates'),
    (['--anchor-kl', '-1'], 'anchor_kl must be >= 0'),
    (['--explore-mode', 'bogus'], 'explore_mode'),
    (['--imitation', 'exact'], 'imitation must be'),
    (['--workers', '0'], 'workers must be >= 1'),
    (['--workers', '9', '--batch-episodes', '8'], 'workers must be >= 1 and <= batch_episodes'),
    (['--distill-rounds', '-1'], 'distill_rounds must be >= 0'),
    (['--distill-lr', '0'], 'distill_lr must be > 0'),
    (['--distill-samples', '0'], 'distill_samples'),
    (['--distill-anchor-kl', '-1'], 'distill_anchor_kl must be >= 0'),
])
def test_cli_bad_flags_one_line_exit_2(tmp_path, capsys, argv, words):
    out = str(tmp_path / 'x.pt')
    assert train_cli.main(argv + ['--out', out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not os.path.exists(out)


def test_cli_bad_out(tmp_path, capsys):
    assert train_cli.main(['--out', str(tmp_path / 'x.txt')]) == 2
    assert '.pt' in capsys.readouterr().err
    assert train_cli.main(['--out', str(tmp_path / 'nodir' / 'x.pt')]) == 2
    assert 'does not exist' in capsys.readouterr().err


def test_every_train_config_field_is_a_flag_with_its_doc():
    from dataclasses import fields
    ap = train_cli.build_parser()
    flags = {a.dest: a for a in ap._actions}
    for f in fields(TrainConfig):
        a = flags.get(f.name) or flags.get(f'field_{f.name}')
        assert a is not None, f'no flag for {f.name}'
        assert a.help and len(a.help) > 10, f.name
    assert '--anchor-kl' in ap.format_help()          # every help text formats (argparse expands %)


def test_field_flags_override_the_recipe_and_unset_ones_leave_it():
    recipe = train_cli.config_from_args(train_cli.build_parser().parse_args(['--out', 'x.pt']))
    a = train_cli.build_parser().parse_args(['--out', 'x.pt', '--anchor-kl', '0.5', '--no-team-distance',
                                             '--lr-actor', '1e-4', '--dagger-rounds', '2'])
    cfg = train_cli.config_from_args(a)
    assert (cfg.anchor_kl, cfg.team_distance, cfg.lr_actor, cfg.dagger_rounds) == (0.5, False, 1e-4, 2)
    assert recipe.team_distance and recipe.imitation == 'milp' and recipe.distill_rounds == 3
    changed = {k for k, v in cfg.to_dict().items() if v != recipe.to_dict()[k]}
    assert changed == {'anchor_kl', 'team_distance', 'lr_actor', 'dagger_rounds'} - \
        {k for k in ('dagger_rounds',) if recipe.dagger_rounds == 2}
    off = train_cli.config_from_args(train_cli.build_parser().parse_args(
        ['--out', 'x.pt', '--imitation', 'none', '--imitation-pretrain-steps', '0', '--dagger-rounds', '0']))
    assert off.imitation is None


def test_field_flag_of_the_wrong_type_is_one_line_exit_2(capsys):
    with pytest.raises(SystemExit) as ei:
        train_cli.main(['--out', 'x.pt', '--lr-actor', 'fast'])
    assert ei.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and '--lr-actor' in err, err


def test_cli_unknown_flag_exit_2():
    r = subprocess.run([sys.executable, '-m', 'stage_planner.cli.train', '--bogus', '--out', 'x.pt'],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert 'unrecognized arguments' in r.stderr


@pytest.mark.slow
def test_training_smoke_improves_over_untrained(tmp_path):
    """20 updates on simple_case (p = 0.5): the greedy policy beats the untrained one. (No wall-time
    cap: on a loaded machine a cap would cut the updates, and speed is the benchmarks' business.)"""
    from topo_map.loader import ScenarioOverrides, load_map
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=0.5))
    cfg = TrainConfig(passable_prob=0.5, updates=20, batch_episodes=32, eval_every=10, eval_episodes=200,
                      heads=2, td_lambda=0.8, beta_start=0.5, max_minutes=60.0, seed=0)
    res = train_mod.train(cfg, topo, progress=False, log=lambda s: None)
    assert res['updates_run'] == 20
    first, best = res['curve'][0]['mean_capture_time'], res['best_eval'].mean_capture_time
    assert first >= 19.0                 # untrained greedy: never captures on this map
    assert best < first - 5.0, res['curve']
    # the CLI writes every artefact
    out = str(tmp_path / 'p.pt')
    rc = train_cli.main(['--passable-prob', '0.5', '--updates', '2', '--final-eval-episodes', '100',
                         '--no-progress', '--out', out])
    assert rc == 0
    for ext in ('.pt', '.json', '.curve.csv', '.curve.png'):
        assert os.path.isfile(out[:-3] + ext)
    # the card's stage-eval command reproduces the card's number exactly
    import contextlib, io, json, shlex
    from stage_planner.cli import eval as eval_cli
    card = json.load(open(out[:-3] + '.json'))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert eval_cli.main(shlex.split(card['eval']['command'])[1:] + ['--json']) == 0
    assert json.loads(buf.getvalue())['mean_capture_time'] == card['eval']['mean_capture_time']


@pytest.mark.slow
def test_training_is_deterministic_for_a_seed():
    """Same config and seed -> bit-identical actor and critic (with every trick of the committed
    simple-case config on), so a committed policy can be reproduced from its card."""
    import torch
    from topo_map.loader import ScenarioOverrides, load_map
    from stage_planner.learning.train import train
    yml = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       'ros2_ws', 'src', 'stage_planner', 'config', 'train_simple_case.yaml')
    cfg = TrainConfig.from_dict({'passable_prob': 0.7, 'seed': 1, 'updates': 4, 'batch_episodes': 16,
                                 'eval_every': 2, 'eval_episodes': 20}, TrainConfig.from_yaml(yml)).validate()
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=0.7))
    runs = [train(cfg, topo, progress=False, log=lambda s: None)['trainer'] for _ in range(2)]
    for a, b in ((runs[0].actor, runs[1].actor), (runs[0].critic, runs[1].critic)):
        sa, sb = a.state_dict(), b.state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
