"""evaluate() and the stage-eval CLI: JSON keys, reproducibility, statistics, bad input."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from topo_map.loader import load_map
from stage_planner.planners.baselines import ConservativePlanner
from stage_planner.core.evaluate import evaluate
from stage_planner.cli.eval import main
from stage_planner.core.policy import RandomPolicy
from stage_planner.core.stats import Z95, mean_ci95, runs_ci95

KEYS = {'mean_capture_time', 'ci95', 'capture_rate', 'episodes', 'map', 'map_hash', 'policy', 'baseline',
        'passable_prob', 'seed', 'seconds'}


def run(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    c = capsys.readouterr()
    return rc, c.out, c.err


def test_mean_ci95():
    m, h = mean_ci95([1, 2, 3, 4])
    assert m == 2.5 and h == pytest.approx(Z95 * np.std([1, 2, 3, 4], ddof=1) / 2)
    assert mean_ci95([7]) == (7.0, 0.0)
    with pytest.raises(ValueError):
        mean_ci95([])


def test_runs_ci95_counts_shared_episodes_once():
    ep = np.random.default_rng(0).normal(10, 3, 500)                 # the list's episodes
    same = [ep, ep + 0.01, ep - 0.01]                                   # three runs, almost identical
    m, h = runs_ci95(same, seed_term=False)
    assert m == pytest.approx(ep.mean()) and h == pytest.approx(mean_ci95(ep)[1], rel=1e-3)
    assert h > 1.6 * mean_ci95(np.concatenate(same))[1]                 # pooled as 1,500: far too narrow
    # the seed term: runs whose means differ widen it; on a one-run list there is none
    apart = [ep, ep + 1.0, ep - 1.0]
    assert runs_ci95(apart)[1] > runs_ci95(apart, seed_term=False)[1] + 0.5
    assert runs_ci95([ep]) == runs_ci95([ep], seed_term=False) == pytest.approx(mean_ci95(ep))
    # a run that stopped early is a prefix: the mean pools what was run
    m2, _ = runs_ci95([[1.0, 2.0, 3.0], [5.0]])
    assert m2 == pytest.approx(11 / 4)
    with pytest.raises(ValueError, match='without episodes'):
        runs_ci95([[1.0], []])


def test_evaluate_counts_and_reproducible():
    topo = load_map('simple_case')
    r1 = evaluate(topo, RandomPolicy(), episodes=150, seed=3, batch=64)
    r2 = evaluate(topo, RandomPolicy(), episodes=150, seed=3, batch=64)
    r3 = evaluate(topo, RandomPolicy(), episodes=150, seed=4, batch=64)
    assert r1.episodes == 150 and len(r1.capture_times) == 150
    assert np.array_equal(r1.capture_times, r2.capture_times)
    assert not np.array_equal(r1.capture_times, r3.capture_times)
    assert r1.mean_capture_time == pytest.approx(r1.capture_times.mean())
    assert r1.capture_rate == pytest.approx(r1.captured.mean())
    # uncaptured episodes count T
    assert (r1.capture_times[~r1.captured] == topo.scenario.horizon).all()
    assert (r1.capture_times <= topo.scenario.horizon).all()


def test_episode_list_is_shared_by_policies():
    """Batch j replays Scenario(seed*1000+j) whatever the policy does: two different planners see
    the same target starts and edge statuses, and a prefix of the episodes is a prefix of the list."""
    from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
    topo = load_map('simple_case')
    env = SearchEnv(topo, EnvConfig(batch_size=20))
    env.reset(Scenario(seed=5 * 1000 + 1))
    want = env.target.copy()
    a = evaluate(topo, RandomPolicy(), episodes=40, seed=5, batch=20)
    b = evaluate(topo, ConservativePlanner(), episodes=40, seed=5, batch=20)
    short = evaluate(topo, ConservativePlanner(), episodes=25, seed=5, batch=20)
    assert np.array_equal(short.capture_times, b.capture_times[:25])
    assert not np.array_equal(a.capture_times, b.capture_times)
    env.reset(Scenario(seed=5 * 1000 + 1))
    assert np.array_equal(env.target, want)


def test_cli_milp_baseline(capsys):
    """The MILP through the same evaluator and flags as every other method."""
    rc, out, err = run(['--map', 'simple_case', '--baseline', 'milp', '--episodes', '6', '--batch', '6',
                        '--milp-horizon', '4', '--milp-time-limit', '2', '--json'], capsys)
    assert rc == 0, err
    d = json.loads(out)
    assert d['policy'] == 'milp' and d['milp']['horizon'] == 4 and d['episodes'] == 6
    assert 0 < d['mean_capture_time'] <= 20


def test_evaluate_rejects_bad_args():
    topo = load_map('simple_case')
    with pytest.raises(ValueError, match='episodes'):
        evaluate(topo, RandomPolicy(), episodes=0)
    with pytest.raises(ValueError, match='batch'):
        evaluate(topo, RandomPolicy(), episodes=5, batch=0)
    with pytest.raises(ValueError, match='raise batch'):
        evaluate(topo, RandomPolicy(), episodes=2000, batch=1)


def test_cli_json(capsys):
    rc, out, err = run(['--map', 'simple_case', '--baseline', 'conservative', '--episodes', '300',
                        '--seed', '2', '--batch', '100', '--json'], capsys)
    assert rc == 0, err
    d = json.loads(out)
    assert KEYS <= set(d)
    assert d['episodes'] == 300 and d['map'] == 'simple_case' and d['policy'] == 'conservative'
    assert d['passable_prob'] == 0.5 and d['seed'] == 2 and d['map_hash'] == load_map('simple_case').content_hash()
    r = evaluate(load_map('simple_case'), ConservativePlanner(), episodes=300, seed=2, batch=100)
    assert d['mean_capture_time'] == pytest.approx(r.mean_capture_time) and d['ci95'] == pytest.approx(r.ci95)


def test_cli_overrides_and_table(capsys):
    rc, out, _ = run(['--map', 'office', '--baseline', 'random', '--episodes', '20', '--passable-prob', '0.2',
                      '--num-robots', '3', '--horizon', '7', '--json'], capsys)
    d = json.loads(out)
    assert rc == 0 and d['passable_prob'] == 0.2 and d['num_robots'] == 3 and d['horizon'] == 7
    assert d['mean_capture_time'] <= 7
    rc, out, _ = run(['--map', 'simple_case', '--baseline', 'optimistic', '--episodes', '20'], capsys)
    assert rc == 0 and 'mean capture time' in out and not out.lstrip().startswith('{')


def test_cli_lookahead_over_a_planner(capsys):
    rc, out, _ = run(['--map', 'simple_case', '--baseline', 'optimistic', '--episodes', '8', '--lookahead', '2',
                      '--json'], capsys)
    d = json.loads(out)
    assert rc == 0 and d['policy'] == 'lookahead[optimistic, 2]' and d['lookahead'] == 2 and d['episodes'] == 8


def test_cli_exact_baseline(capsys):
    rc, out, _ = run(['--map', 'simple_case', '--baseline', 'exact', '--episodes', '50', '--json'], capsys)
    assert rc == 0 and json.loads(out)['policy'] == 'exact'


@pytest.mark.parametrize('argv, needle', [
    (['--map', 'nowhere', '--baseline', 'random'], 'not a shipped map'),
    (['--map', 'simple_case', '--baseline', 'nope'], 'unknown planner'),
    (['--map', 'simple_case', '--baseline', 'milp', '--milp-horizon', '0'], 'horizon must be an integer >= 1'),
    (['--map', 'simple_case', '--baseline', 'milp', '--milp-time-limit', 'soon'], 'invalid float'),
    (['--map', 'simple_case', '--policy', 'nope.pt'], 'no such checkpoint file'),
    (['--map', 'simple_case'], 'required'),
    (['--map', 'simple_case', '--baseline', 'random', '--policy', 'x.pt'], 'not allowed'),
    (['--baseline', 'random'], 'required'),
    (['--map', 'simple_case', '--baseline', 'random', '--episodes', '0'], '--episodes'),
    (['--map', 'simple_case', '--baseline', 'random', '--episodes', 'ten'], 'invalid int'),
    (['--map', 'simple_case', '--baseline', 'random', '--batch', '0'], '--batch'),
    (['--map', 'simple_case', '--baseline', 'random', '--passable-prob', '-0.1'], '--passable-prob'),
    (['--map', 'simple_case', '--baseline', 'random', '--num-robots', '0'], '--num-robots'),
    (['--map', 'simple_case', '--baseline', 'random', '--horizon', '0'], '--horizon'),
    (['--map', 'simple_case', '--policy', '/no/such/file.pt'], 'no such checkpoint'),
    (['--map', 'office', '--baseline', 'exact'], 'stationary targets only'),
    (['--map', 'simple_case', '--baseline', 'random', '--frobnicate'], 'unrecognized'),
    (['--map', 'simple_case', '--baseline', 'optimistic', '--lookahead', '-1'], '--lookahead must be >= 0'),
    (['--map', 'simple_case', '--baseline', 'optimistic', '--lookahead', '2', '--sample'], 'no --sample'),
])
def test_cli_bad_input_one_line_exit_2(capsys, argv, needle):
    rc, out, err = run(argv, capsys)
    assert rc == 2 and needle in err and err.count('\n') == 1 and 'Traceback' not in err and out == ''


def test_cli_garbage_checkpoint(capsys, tmp_path):
    f = tmp_path / 'bad.pt'
    f.write_bytes(b'not a checkpoint')
    rc, out, err = run(['--map', 'simple_case', '--policy', str(f)], capsys)
    assert rc == 2 and err.count('\n') == 1 and 'Traceback' not in err


def test_cli_bad_map_file(capsys, tmp_path):
    f = tmp_path / 'm.yaml'
    f.write_text('format: stage_topo_map\nversion: 1\nname: [unclosed\n')
    rc, _, err = run(['--map', str(f), '--baseline', 'random'], capsys)
    assert rc == 2 and str(f) in err and err.count('\n') == 1


def test_module_subprocess_bad_input_one_line():
    """The fast tier's process check of stage-eval (exit 2, one stderr line); the full run adds a good run."""
    r = subprocess.run([sys.executable, '-m', 'stage_planner.cli.eval', '--map', 'lab_demo'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr


@pytest.mark.slow
def test_module_subprocess():
    r = subprocess.run([sys.executable, '-m', 'stage_planner.cli.eval', '--map', 'lab_demo', '--baseline',
                        'optimistic', '--episodes', '10', '--json'], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and KEYS <= set(json.loads(r.stdout))
    r = subprocess.run([sys.executable, '-m', 'stage_planner.cli.eval', '--map', 'lab_demo'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr


def _untrained_checkpoint(tmp_path, topo):
    ckpt = pytest.importorskip('stage_planner.learning.checkpoint')
    from stage_planner.learning.models import build_models
    from stage_planner.core.observation import MapStatic
    from stage_planner.learning.train_config import TrainConfig
    actor, _ = build_models(TrainConfig(), MapStatic.from_topo(topo))   # the trainer's architecture
    path = str(tmp_path / 'untrained.pt')
    ckpt.save_policy(path, actor, topo)
    return path


def test_cli_policy_checkpoint(capsys, tmp_path):
    path = _untrained_checkpoint(tmp_path, load_map('simple_case'))
    rc, out, err = run(['--map', 'simple_case', '--policy', path, '--episodes', '16', '--batch', '8', '--json'],
                       capsys)
    assert rc == 0, err
    d = json.loads(out)
    assert d['policy_file'] == path and d['episodes'] == 16 and 0 < d['mean_capture_time'] <= 20
    rc, out, err = run(['--map', 'lab_demo', '--policy', path, '--episodes', '4'], capsys)   # other map
    assert rc == 2 and err.count('\n') == 1 and 'Traceback' not in err and out == ''


class _Broken:
    name = 'broken'

    def act(self, obs, rng, greedy=True):
        raise RuntimeError('shapes cannot be multiplied\nsecond line')


def test_cli_policy_crash_is_one_line(capsys, monkeypatch):
    import stage_planner.cli.eval as ev
    monkeypatch.setattr(ev, 'resolve', lambda spec, topo, milp=None: _Broken())
    rc, out, err = run(['--map', 'simple_case', '--baseline', 'random', '--episodes', '4'], capsys)
    assert rc == 2 and 'broken' in err and 'RuntimeError' in err and err.count('\n') == 1 and out == ''


def test_threads_flag_limits_numpy_blas_and_openmp_too(capsys):
    """``--threads 1`` is one core: numpy's BLAS and OpenMP pools are limited with torch's own."""
    import torch
    from threadpoolctl import threadpool_info, threadpool_limits
    before_torch = torch.get_num_threads()
    with threadpool_limits(limits=2):            # restored on exit: the rest of the session is unchanged
        assert main(['--map', 'simple_case', '--baseline', 'optimistic', '--episodes', '4', '--threads', '1']) == 0
        pools = threadpool_info()
        assert pools and all(p['num_threads'] == 1 for p in pools), pools
        assert torch.get_num_threads() == 1
    torch.set_num_threads(before_torch)
    capsys.readouterr()


@pytest.mark.slow
def test_limit_threads_before_torch_is_imported_holds_once_it_is():
    """A planner-only process does not import torch for its thread limit; torch loaded afterwards
    starts with that many threads all the same."""
    code = ('import sys; from stage_planner.core.machine import limit_threads; limit_threads(1); '
            'print("torch" in sys.modules); import torch; print(torch.get_num_threads())')
    env = {k: v for k, v in os.environ.items() if k not in ('OMP_NUM_THREADS', 'MKL_NUM_THREADS')}
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0 and r.stdout.split() == ['False', '1'], r.stderr
