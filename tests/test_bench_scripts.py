"""scripts/run_benchmarks.py (smoke run, resumability, bad flags) and scripts/bench_speed.py (bad flags, quick run)."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from in_process import first_case_fast, load_script, main_in_process

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


_load = load_script


def _run(script, *args, timeout=600):
    # the timeout guards against a hang, nothing more: a loaded 2-core machine takes minutes
    return subprocess.run([sys.executable, os.path.join(REPO, 'scripts', script), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)


@pytest.mark.slow
def test_smoke_run_writes_report_and_resumes(tmp_path):
    out, pol = tmp_path / 'res', tmp_path / 'pol'
    r = _run('run_benchmarks.py', '--smoke', '--out', str(out), '--policies', str(pol))
    assert r.returncode == 0, r.stderr[-2000:]
    for f in ('benchmarks.md', 'benchmarks.csv', 'benchmarks.png'):
        assert (out / f).stat().st_size > 0
    md = (out / 'benchmarks.md').read_text()
    assert 'REDUCED CONFIGURATION' in md and 'nproc' not in md and 'cores' in md and '--smoke' in md
    for label in ('STAGE', 'optimistic SP', 'conservative SP', 'MILP'):
        assert label in md
    raw = sorted(f for f in os.listdir(out / 'benchmarks_raw') if f.endswith('.json'))
    assert len(raw) == 5
    milp = json.loads((out / 'benchmarks_raw' / 'simple_case_n2_milp.json').read_text())
    assert milp['episodes'] == 10 and milp['milp']['solves'] > 0
    opt = json.loads((out / 'benchmarks_raw' / 'simple_case_n2_optimistic.json').read_text())
    assert opt['episodes'] == 50 and all(0 <= c <= 20 for c in opt['capture_times'])
    # the same episode list: the MILP's episodes are a prefix of the planners' list, so a
    # deterministic planner re-evaluated on the prefix gives the prefix of its capture times
    bench = _load('run_benchmarks')
    from stage_planner.planners.baselines import BASELINES
    from stage_planner.core.evaluate import evaluate
    again = evaluate(bench.topo_for('simple_case', 2, 20), BASELINES['optimistic'](), 10, 7, 25)
    assert again.capture_times.tolist() == opt['capture_times'][:10]
    # trained policies with model cards
    assert (pol / 'simple_case' / 'stage_n2_s0.pt').exists() and (pol / 'simple_case' / 'stage_n2_s0.json').exists()
    # ... whose cards carry the benchmark evaluation of exactly that checkpoint
    card = json.loads((pol / 'simple_case' / 'stage_n2_s0.json').read_text())
    st = json.loads((out / 'benchmarks_raw' / 'simple_case_n2_stage_s0.json').read_text())
    assert card['eval']['episodes'] == st['episodes'] == 50
    assert card['eval']['mean_capture_time'] == pytest.approx(st['mean_capture_time'])
    # ... and the stage-eval command stored with it reproduces that number exactly
    import contextlib, io, shlex
    from stage_planner.cli import eval as eval_cli
    buf = io.StringIO()
    with contextlib.chdir(REPO), contextlib.redirect_stdout(buf):
        assert eval_cli.main(shlex.split(card['eval']['command'])[1:] + ['--json']) == 0
    assert json.loads(buf.getvalue())['mean_capture_time'] == card['eval']['mean_capture_time']
    # resumable: a second run skips everything
    r2 = _run('run_benchmarks.py', '--smoke', '--out', str(out), '--policies', str(pol))
    assert r2.returncode == 0 and '0 configuration(s) to run, 5 already done' in r2.stderr
    # ... but a policy trained with another training config is trained again, never reused
    r3 = _run('run_benchmarks.py', '--smoke', '--train-batch', '4', '--out', str(out), '--policies', str(pol))
    assert r3.returncode == 0 and '2 configuration(s) to run, 3 already done' in r3.stderr, r3.stderr[-2000:]
    card = json.loads((pol / 'simple_case' / 'stage_n2_s0.json').read_text())
    assert card['train_config']['batch_episodes'] == 4
    # ... and a report for another training config leaves those results out, and says so
    r4 = _run('run_benchmarks.py', '--smoke', '--train-batch', '2', '--report-only', '--out', str(out),
              '--policies', str(pol))
    md = (out / 'benchmarks.md').read_text()
    assert r4.returncode == 0 and 'Left out: 2 learned result(s)' in md and 'simple_case_n2_stage_s0.json' in md
    assert '| 2 | not run |' not in md and 'STAGE |' not in md.split('## simple_case')[1].split('\n')[2]
    # the committed policies re-evaluated on a fresh episode list, against their rows
    r5 = main_in_process(_load('check_fresh_seed').main, ['--smoke', '--train-batch', '4', '--out', str(out),
                                                           '--policies', str(pol), '--fresh-episodes', '30'])
    assert r5.returncode == 0, r5.stderr[-2000:]
    fresh = json.loads((out / 'benchmarks_fresh.json').read_text())
    assert sorted(os.path.basename(k) for k in fresh) == ['optimistic:simple_case:n2', 'stage_n2_s0.pt',
                                                          'structure_blind_n2_s0.pt']
    fmd = (out / 'benchmarks_fresh.md').read_text()
    assert 'of 2 rows reproduced' in fmd and 'of 2 policies reproduce their own' in fmd and 'not run' not in fmd
    for key, ev in fresh.items():
        assert ev['episodes'] == 30 and ev['seed'] == 4242 and '--seed 4242' in ev['command']
        assert len(ev['capture_times']) == 30 and np.mean(ev['capture_times']) == pytest.approx(ev['mean_capture_time'])
        if key.endswith('.pt'):
            assert f'{ev["mean_capture_time"]:.2f} +- {ev["ci95"]:.2f}' in fmd
            d = ev['mean_capture_time'] - fresh['optimistic:simple_case:n2']['mean_capture_time']
            assert f'| {d:+.2f} |' in fmd
    # the breakdown by target start: its rows split the first K = 10 episodes (the MILP ran 10)
    r6 = main_in_process(_load('benchmark_breakdown').main, ['--smoke', '--train-batch', '4', '--out', str(out),
                                                             '--policies', str(pol)])
    assert r6.returncode == 0, r6.stderr[-2000:]
    bmd = (out / 'benchmark_breakdown.md').read_text().split('## simple_case, N = 2')[1]
    table = [l.split(' | ') for l in bmd.splitlines() if l.startswith('| ') and not l.startswith('| target')]
    nodes, total = [t for t in table if t[0] != '| all'], next(t for t in table if t[0] == '| all')
    assert sum(int(t[1]) for t in nodes) == int(total[1]) == 10
    stage = json.loads((out / 'benchmarks_raw' / 'simple_case_n2_stage_s0.json').read_text())['capture_times'][:10]
    assert float(total[2]) == pytest.approx(np.mean(stage), abs=0.005)


TINY_MAP = """format: stage_topo_map
version: 1
name: my_map
frame_id: map
nodes:
- {id: 1, x: 0.0, y: 0.0}
- {id: 2, x: 2.0, y: 0.0}
- {id: 3, x: 4.0, y: 0.0}
- {id: 4, x: 2.0, y: 2.0}
- {id: 5, x: 4.0, y: 2.0}
edges: [[1, 2], [2, 3], [2, 4], [4, 5], [3, 5]]
vulnerable_edges:
- {edge: [3, 5], p: 0.5}
scenario:
  robots:
  - {name: robot1, start: 1}
  target_prior: {3: 0.5, 5: 0.5}
  horizon: 8
"""


@pytest.mark.slow
def test_maps_path_outside_the_package_writes_its_report(tmp_path):
    mp, out, pol = tmp_path / 'my_map.yaml', tmp_path / 'res', tmp_path / 'pol'
    mp.write_text(TINY_MAP)
    r = _run('run_benchmarks.py', '--smoke', '--maps', str(mp), '--episodes', '10', '--milp-episodes', '4',
             '--eval-batch', '5', '--out', str(out), '--policies', str(pol))
    assert r.returncode == 0, r.stderr[-2000:]
    md = (out / 'benchmarks.md').read_text()
    assert md.startswith('# Benchmarks: mean capture time vs team size (MY_MAP)\n')
    assert 'OFFICE' not in md and '## my_map' in md and '5-node map' in md and '2 of 5 nodes (my_map)' in md
    # the learned policy's card names the map by its path, so its stage-eval command runs
    card = json.loads((pol / 'my_map' / 'stage_n2_s0.json').read_text())
    assert f'--map {mp} ' in card['eval']['command']
    import contextlib, io, shlex
    from stage_planner.cli import eval as eval_cli
    buf = io.StringIO()
    with contextlib.chdir(REPO), contextlib.redirect_stdout(buf):
        assert eval_cli.main(shlex.split(card['eval']['command'])[1:] + ['--json']) == 0
    assert json.loads(buf.getvalue())['mean_capture_time'] == card['eval']['mean_capture_time']


def _run_in_process(script, *args):
    """``_run`` as the script's ``main(args)`` in this process (same cwd)."""
    return main_in_process(load_script(script[:-3]).main, args, cwd=REPO)


RUN_BENCHMARKS_BAD = [
    (['--maps', 'nosuchmap'], '--maps'),
    (['--team-sizes', '0'], '--team-sizes'),
    (['--episodes', '0'], '--episodes'),
    (['--jobs', '0'], '--jobs'),
    (['--methods', 'dqn'], 'unknown method'),
    (['--train-minutes', '-1'], '--train-minutes'),
    (['--train-config', '/nonexistent.yaml'], '--train-config'),
    (['--episodes', 'many'], 'invalid int'),
    (['--lookahead-samples', '0'], '--lookahead-samples must be >= 1'),
    (['--lookahead-episodes', '0'], '--lookahead-episodes must be >= 1'),
    (['--milp-episodes', '0'], '--milp-episodes must be >= 1'),
    (['--methods', 'stage_lookahed'], "unknown method 'stage_lookahed'"),
]
BENCH_SPEED_BAD = [
    (['--reps', '10'], '--reps'),
    (['--batch', '0'], '--batch'),
    (['--sizes', '2'], '--sizes'),
    (['--out', '/nonexistent/dir'], '--out'),
    (['--threads', 'x'], 'invalid int'),
]


def _check_run_benchmarks_bad_flag(r, needle, tmp_path):
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in r.stderr
    assert not os.listdir(tmp_path)          # changed no state


@pytest.mark.parametrize('args,needle', first_case_fast(RUN_BENCHMARKS_BAD))
def test_run_benchmarks_bad_flags_one_line(args, needle, tmp_path):
    # --out and --policies in tmp_path: a flag the check let through would write there, not in the repository
    _check_run_benchmarks_bad_flag(_run('run_benchmarks.py', '--out', str(tmp_path), '--policies', str(tmp_path / 'pol'),
                                        *args), needle, tmp_path)


@pytest.mark.parametrize('args,needle', RUN_BENCHMARKS_BAD)
def test_run_benchmarks_bad_flags_one_line_in_process(args, needle, tmp_path):
    _check_run_benchmarks_bad_flag(_run_in_process('run_benchmarks.py', '--out', str(tmp_path), '--policies',
                                                    str(tmp_path / 'pol'), *args), needle, tmp_path)


def _check_bench_speed_bad_flag(r, needle):
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in r.stderr


@pytest.mark.parametrize('args,needle', first_case_fast(BENCH_SPEED_BAD))
def test_bench_speed_bad_flags_one_line(args, needle):
    _check_bench_speed_bad_flag(_run('bench_speed.py', *args), needle)


@pytest.mark.parametrize('args,needle', BENCH_SPEED_BAD)
def test_bench_speed_bad_flags_one_line_in_process(args, needle):
    _check_bench_speed_bad_flag(_run_in_process('bench_speed.py', *args), needle)


def test_synthetic_maps_are_valid_connected_and_deterministic():
    speed = _load('bench_speed')
    for n in (17, 70, 500):
        a, b = speed.synthetic_map(n), speed.synthetic_map(n)
        assert a.num_nodes == n and a.content_hash() == b.content_hash()   # deterministic
        assert 2 <= len(a.vulnerable) and len(a.scenario.robots) == 5       # loader checked connectivity


def test_time_to_quality_reads_simple_case_and_office_n2_cards(tmp_path):
    speed = _load('bench_speed')
    curve = [{'update': 0, 'episodes': 0, 'mean_capture_time': 20.0, 'wall_s': 1.0},
             {'update': 5, 'episodes': 320, 'mean_capture_time': 10.4, 'wall_s': 30.0},
             {'update': 10, 'episodes': 640, 'mean_capture_time': 10.0, 'wall_s': 60.0}]
    for name, m, eval_ in (('a', {'name': 'simple_case', 'num_robots': 2}, {'exact_optimum': 5.0}),
                           ('b', {'name': 'office', 'num_robots': 2}, None),
                           ('c', {'name': 'office', 'num_robots': 3}, None)):
        (tmp_path / f'{name}.json').write_text(json.dumps({'format': 'stage_policy', 'map': m, 'eval': eval_,
                                                          'curve': curve, 'wall_time_s': 61.0}))
    got = {os.path.basename(r['card']): r for r in speed.time_to_quality(str(tmp_path / '*.json'))}
    assert sorted(got) == ['a.json', 'b.json']                     # office N=3 is not read
    assert got['a.json']['reference'] == 'exact optimum' and got['a.json']['wall_s_to_within_5pct'] is None
    assert got['b.json']['reference'] == 'best on curve' and got['b.json']['wall_s_to_within_5pct'] == 30.0


@pytest.mark.slow
def test_bench_speed_quick_run_writes_md_and_json(tmp_path):
    r = _run('bench_speed.py', '--quick', '--out', str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads((tmp_path / 'speed.json').read_text())
    assert {t['map'] for t in res['throughput']} == {'simple_case', 'office'}
    assert all(t['steps_per_s'] > 0 for t in res['throughput'])
    assert [t['map'] for t in res['trainer']] == ['simple_case', 'office']
    assert all(t['env_steps'] > 0 and t['s_per_update'] > 0 for t in res['trainer'])
    assert [x['n'] for x in res['latency']] == [17, 70]
    assert res['sim']['measured'] is True and res['sim']['real_time_factor'] > 1
    md = (tmp_path / 'speed.md').read_text()
    assert 'cores' in md and 'RTF' in md and '--quick' in md and 'Whole training updates' in md


def test_report_only_marks_a_partial_table_reduced(tmp_path):
    bench = _load('run_benchmarks')
    raw = tmp_path / 'benchmarks_raw'
    raw.mkdir()
    row = {'map': 'office', 'team_size': 2, 'method': 'optimistic', 'seed': None, 'episodes': 1000,
           'capture_times': [10, 30] * 500, 'capture_rate': 0.5, 'mean_capture_time': 20.0, 'total_s': 1.0}
    (raw / 'office_n2_optimistic.json').write_text(json.dumps(row))
    assert bench.main(['--report-only', '--out', str(tmp_path)]) == 0
    md = (tmp_path / 'benchmarks.md').read_text()
    assert 'REDUCED CONFIGURATION' in md and '20.00 +- 0.62' in md and 'not run' not in md.split('## office')[0]
    assert 'STAGE has no results' in md
    csv = (tmp_path / 'benchmarks.csv').read_text().splitlines()
    assert csv[0].startswith('map,team_size,method') and csv[1].startswith('office,2,optimistic,20.0000')


def test_table1_counts_seeds_within_two_percent_of_the_optimum(tmp_path):
    t1 = _load('reproduce_table1')
    work = tmp_path / 'runs'
    work.mkdir()
    opt = {0.3: 5.0, 0.5: 4.6, 0.7: 4.2}
    for seed, m in enumerate((4.21, 4.40)):        # 4.21 <= 1.02 * 4.2 = 4.284 < 4.40
        (work / f'none_p07_s{seed}.json').write_text(json.dumps(
            {'variant': 'none', 'p': 0.7, 'seed': seed, 'mean_capture_time': m, 'ci95': 0.06, 'episodes': 10,
             'updates_run': 3, 'episodes_trained': 8, 'train_wall_s': 1.0, 'command': 'x'}))
    md, csv_ = tmp_path / 't.md', tmp_path / 't.csv'
    args = t1.argparse.Namespace(work=str(work), md=str(md), csv=str(csv_), config=t1.CONFIG, updates=None,
                                 max_minutes=None, train_eval_episodes=None, episodes=10, machine_note='quiet',
                                 title='Default recipe on simple_case')
    t1.write_table([], opt, args, 0.0)
    text = md.read_text()
    assert text.startswith('# Default recipe on simple_case (mean capture time')
    assert '| STAGE | not run | not run | 1 of 2 |' in text
    assert '2 training seed(s) per cell' in text and 'quiet' in text
    assert '4.305 ± 0.095' in text          # mean and SD over the two seeds
    (work / 'none_p05_s0.json').write_text(json.dumps(
        {'variant': 'none', 'p': 0.5, 'seed': 0, 'mean_capture_time': 4.6, 'ci95': 0.06, 'episodes': 10,
         'updates_run': 3, 'episodes_trained': 8, 'train_wall_s': 1.0, 'command': 'x'}))
    t1.write_table([], opt, args, 0.0)
    assert '1-2 training seed(s) per cell' in md.read_text()    # cells with unequal seed counts
    assert 'Runs by machine' not in md.read_text()
    rec = json.loads((work / 'none_p05_s0.json').read_text())
    (work / 'none_p05_s0.json').write_text(json.dumps({**rec, 'machine': '2 CPUs, AMD EPYC; quiet'}))
    t1.write_table([], opt, args, 0.0)
    assert 'Runs by machine: 2 CPUs, AMD EPYC; quiet: 1; not recorded (trained before runs recorded their machine): 2.' \
        in md.read_text()
    # every run stopped after 3 of the config's updates: the wall-clock cap bound them
    from stage_planner.learning.train_config import TrainConfig
    cfg = TrainConfig.from_yaml(t1.CONFIG)
    assert (f'3 of the 3 runs stopped at the wall-clock cap ({cfg.max_minutes:g} min) before {cfg.updates} '
            'updates (STAGE: 3, 3-3 updates)') in md.read_text()
    t1.write_table([], opt, t1.argparse.Namespace(**{**vars(args), 'updates': 3}), 0.0)
    assert 'wall-clock cap' not in md.read_text()       # 3 updates asked, 3 run


@pytest.mark.parametrize('argv, words', [(['--variants', 'none,bogus'], 'bogus'),
                                         (['--ps', '0.4'], "--ps '0.4'"), (['--ps', 'x'], "--ps 'x'"),
                                         (['--workers', '0'], '--workers must be >= 1')])
def test_table1_bad_flag_is_one_line_error(tmp_path, argv, words):
    r = _run('reproduce_table1.py', *argv, '--work', str(tmp_path / 'w'))
    assert r.returncode == 2 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / 'w').exists()


def test_report_why_reads_the_curves_and_the_milp_comparison(monkeypatch):
    rb = _load('run_benchmarks')
    curves = {'a': [{'update': 0, 'mean_capture_time': 20.0}, {'update': 5, 'mean_capture_time': 15.0}],
              'b': [{'update': 0, 'mean_capture_time': 20.0}, {'update': 5, 'mean_capture_time': 14.0},
                    {'update': 10, 'mean_capture_time': 16.0}]}
    monkeypatch.setattr(rb, '_card', lambda r: {'curve': curves[r['policy']]} if r.get('policy') else None)
    rows = [{'method': 'stage', 'policy': 'a'}, {'method': 'stage', 'policy': 'b'}, {'method': 'milp'}]
    text = rb.curve_sentence(rows)
    assert '1 of 2 STAGE policies were at their best at the last evaluation' in text and 'by 2.0 moves' in text
    agg = [{'map': 'm', 'team_size': 2, 'method': 'milp', 'mean_capture_time': 12.0},
           {'map': 'm', 'team_size': 2, 'method': 'optimistic', 'mean_capture_time': 11.0},
           {'map': 'm', 'team_size': 3, 'method': 'milp', 'mean_capture_time': 9.0},
           {'map': 'm', 'team_size': 3, 'method': 'conservative', 'mean_capture_time': 10.0}]
    assert 'm N=2 (optimistic SP)' in rb.milp_vs_planners(agg) and 'N=3' not in rb.milp_vs_planners(agg)
    assert 'below both' in rb.milp_vs_planners(agg[2:])


def test_report_states_stage_against_the_milp_and_the_optimistic_planner():
    rb = _load('run_benchmarks')
    cell = lambda m, N, meth, mean, ci=0.5: {'map': m, 'team_size': N, 'method': meth, 'mean_capture_time': mean,
                                             'ci95': ci}
    agg = [cell('m', 2, 'stage', 12.0), cell('m', 2, 'milp', 13.0), cell('m', 2, 'optimistic', 15.0),
           cell('m', 3, 'stage', 11.3), cell('m', 3, 'milp', 11.0), cell('m', 3, 'optimistic', 12.0),
           cell('m', 4, 'stage', 11.0), cell('m', 4, 'milp', 10.0), cell('m', 4, 'optimistic', 11.5)]
    text = rb.stage_sentence(agg, [], rb.BenchConfig())
    assert ('at or below it in 1 of 3 configurations, above it but inside its 95 % CI in 1, above its CI in 1; '
            'm N=4 11.00 vs 10.00') in text
    assert 'at least 10 % below the optimistic planner in 1 of 3' in text and 'm N=2 20 % below' in text and 'm N=4 4 % below' in text
    assert 'lowest of all methods in 1 of 3' in text


def test_stage_alone_is_not_called_the_lowest():
    rb = _load('run_benchmarks')
    agg = [{'map': 'm', 'team_size': 2, 'method': 'stage', 'mean_capture_time': 12.0, 'ci95': 0.5}]
    text = rb.stage_sentence(agg, [], rb.BenchConfig())
    assert 'no comparison' in text and 'lowest' not in text


@pytest.mark.slow
def test_ray_local_runs_the_reduced_grid_like_the_process_pool(tmp_path):
    """--ray local: every configuration runs as a Ray task and writes the same raw results as a
    run in this process (deterministic planners: identical capture times); resumable as before."""
    pytest.importorskip('ray')
    common = ['--smoke', '--methods', 'optimistic', 'conservative', 'stage', '--policies', str(tmp_path / 'pol')]
    r = _run('run_benchmarks.py', *common, '--out', str(tmp_path / 'ray'), '--ray', 'local', '--jobs', '2')
    assert r.returncode == 0, r.stderr[-2000:]
    assert '3 configuration(s) to run' in r.stderr and (tmp_path / 'ray' / 'benchmarks.md').stat().st_size > 0
    r = _run('run_benchmarks.py', *common, '--out', str(tmp_path / 'here'), '--methods', 'optimistic', 'conservative')
    assert r.returncode == 0, r.stderr[-2000:]
    for m in ('optimistic', 'conservative'):
        a, b = (json.loads((tmp_path / d / 'benchmarks_raw' / f'simple_case_n2_{m}.json').read_text())
                for d in ('ray', 'here'))
        assert a['capture_times'] == b['capture_times'] and len(a['capture_times']) == 50
    assert (tmp_path / 'pol' / 'simple_case' / 'stage_n2_s0.pt').exists()
    again = _run('run_benchmarks.py', *common, '--out', str(tmp_path / 'ray'), '--ray', 'local')
    assert again.returncode == 0 and '0 configuration(s) to run, 3 already done' in again.stderr


def test_ray_flag_is_checked(tmp_path):
    bench = _load('run_benchmarks')
    cfg, _ = bench.parse_args(['--smoke', '--ray', 'local'])
    assert cfg.ray == 'local'
    r = _run('run_benchmarks.py', '--smoke', '--ray')
    assert r.returncode == 2 and r.stderr.count('\n') == 1 and '--ray' in r.stderr


def test_paired_table_differences_episode_by_episode():
    rb = _load('run_benchmarks')
    row = lambda meth, ct, seed=None: {'map': 'm', 'team_size': 2, 'method': meth, 'seed': seed, 'capture_times': ct}
    rows = [row('stage', [3.0, 5.0, 7.0, 9.0], 0), row('stage', [4.0, 6.0, 8.0, 10.0], 1),
            row('milp', [3.0, 5.0, 7.0, 9.0]), row('optimistic', [5.0, 7.0, 9.0])]      # shorter: a prefix
    (line,) = [ln for ln in rb.paired_table(rows, ['m'], [2]) if ln.startswith('| m |')]
    milp, opt = line.split(' | ')[2:4]
    assert milp.startswith('+0.50 +- ') and '(8 pairs, 4 episodes)' in milp   # seed 0: 0, seed 1: +1 each
    assert opt.startswith('-1.50 +- ') and '(6 pairs, 3 episodes)' in opt
    # the CI counts each episode once (per-episode mean over the seeds: 0.5 on all four) and adds
    # the seeds' spread (means 0 and 1): 1.96 * sqrt(0 / 4 + var([0, 1]) / 2)
    assert milp == f'+0.50 +- {1.959963984540054 * np.sqrt(0.5 / 2):.2f} (8 pairs, 4 episodes)'
    assert rb.paired_table([row('milp', [1.0])], ['m'], [2]) == []


def test_a_corrupt_model_card_is_one_line_and_writes_nothing(tmp_path):
    """Resuming over a policy whose card is unreadable names the card and changes no file."""
    out, pol = tmp_path / 'res', tmp_path / 'pol'
    (pol / 'simple_case').mkdir(parents=True)
    (pol / 'simple_case' / 'stage_n2_s0.pt').write_bytes(b'PK\x03\x04')
    (pol / 'simple_case' / 'stage_n2_s0.json').write_text('{"format": ')
    (out / 'benchmarks_raw').mkdir(parents=True)
    raw = {'map': 'simple_case', 'team_size': 2, 'method': 'stage', 'seed': 0, 'episodes': 2,
           'capture_times': [3, 4], 'capture_rate': 1.0, 'mean_capture_time': 3.5, 'total_s': 1.0}
    (out / 'benchmarks_raw' / 'simple_case_n2_stage_s0.json').write_text(json.dumps(raw))
    before = sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob('*'))
    for extra in ([], ['--report-only']):
        r = main_in_process(_load('run_benchmarks').main, ['--smoke', '--out', str(out), '--policies', str(pol), *extra])
        rc, err = r.returncode, r.stderr
        lines = [ln for ln in err.splitlines() if ln.startswith('run_benchmarks.py: error')]
        assert rc == 2 and len(lines) == 1 and 'stage_n2_s0.json' in lines[0] and 'not valid JSON' in lines[0], err
        assert 'Traceback' not in err
    assert sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob('*')) == before


@pytest.mark.parametrize('args, needle', [
    (['--fresh-seed', '7'], "the benchmark's own evaluation seed"),
    (['--fresh-episodes', '0'], '--fresh-episodes must be >= 1'),
    (['--out', '/nonexistent/results'], 'no benchmark results in'),
    (['--maps', 'no_such_map'], '--maps'),
])
def test_check_fresh_seed_bad_flags_one_line(args, needle):
    r = main_in_process(_load('check_fresh_seed').main, args)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its new parent to reap it counts as ended)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def test_pool_workers_die_with_a_killed_parent(tmp_path):
    # run_benchmarks' pool initializer: a sweep stopped by any signal (SIGKILL included) leaves no
    # worker behind to finish its task and write a result
    pids = tmp_path / 'worker.pid'
    script = f'''
import concurrent.futures as cf, multiprocessing as mp, os, time
from stage_planner.core.machine import die_with_parent
def work():
    open({str(pids)!r}, 'w').write(str(os.getpid()))
    time.sleep(120)
if __name__ == '__main__':
    with cf.ProcessPoolExecutor(1, mp_context=mp.get_context('spawn'), initializer=die_with_parent) as ex:
        ex.submit(work).result()
'''
    (tmp_path / 'sweep.py').write_text(script)   # spawn re-imports the task's module: a file, not -c
    parent = subprocess.Popen([sys.executable, str(tmp_path / 'sweep.py')])
    try:
        end = time.monotonic() + 120
        while not (pids.exists() and pids.read_text()) and parent.poll() is None and time.monotonic() < end:
            time.sleep(0.1)
        worker = int(pids.read_text())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(30)
        end = time.monotonic() + 30
        while _alive(worker) and time.monotonic() < end:
            time.sleep(0.1)
        gone = not _alive(worker)
        if not gone:
            os.kill(worker, signal.SIGKILL)
        assert gone, 'the pool worker outlived its SIGKILLed parent'
    finally:
        parent.kill()


TRIAL_LOOKAHEAD_BAD = [
    ([], '--policy is required'),
    (['--policy', 'baseline:optimistic', '--samples', '0'], '--samples must be >= 1'),
    (['--policy', 'baseline:optimistic', '--map', 'no_such_map'], 'no_such_map'),
    (['--policy', 'baseline:nope', '--map', 'simple_case'], "unknown planner 'nope'"),
    (['--policy', 'baseline:optimistic', '--episodes', 'many'], '--episodes'),
]


@pytest.mark.parametrize('args,needle', TRIAL_LOOKAHEAD_BAD)
def test_trial_lookahead_bad_flags_one_line(args, needle, tmp_path):
    r = _run_in_process('trial_lookahead.py', *args, '--out', str(tmp_path / 'rec.json'))
    _check_bench_speed_bad_flag(r, needle)
    assert not os.listdir(tmp_path)


def test_trial_lookahead_base_half_is_the_evaluators_list(tmp_path):
    # the comparison is on the benchmark's episode list: its base half is stage-eval's number
    from topo_map.loader import ScenarioOverrides, load_map
    from stage_planner.core.evaluate import evaluate
    from stage_planner.registry import resolve
    out = tmp_path / 'rec.json'
    r = _run_in_process('trial_lookahead.py', '--map', 'simple_case', '--policy', 'baseline:optimistic',
                        '--episodes', '6', '--eval-batch', '4', '--samples', '2', '--horizon', '20',
                        '--out', str(out))
    assert r.returncode == 0, r.stderr
    rec = json.loads(out.read_text())
    topo = load_map('simple_case', ScenarioOverrides(horizon=20))
    want = evaluate(topo, resolve('baseline:optimistic', topo), 6, seed=7, batch=4)
    assert rec['base']['mean'] == pytest.approx(want.mean_capture_time)
    assert rec['command'].startswith('python scripts/trial_lookahead.py --map simple_case')
    assert rec['paired_difference']['mean'] == pytest.approx(rec['lookahead']['mean'] - rec['base']['mean'])


@pytest.mark.parametrize('args,needle', [
    (['--lookahead-samples', '-1'], '--lookahead-samples >= 0'),
    (['--lookahead-samples', '2'], 'needs --mode pure and a checkpoint or baseline'),
    (['--lookahead-samples', '2', '--policy', 'baseline:optimistic', '--mode', 'dds'], 'needs --mode pure'),
])
def test_bench_decision_latency_bad_lookahead_flags_one_line(args, needle):
    _check_bench_speed_bad_flag(_run_in_process('bench_decision_latency.py', *args), needle)


def test_bench_decision_latency_with_lookahead_reports_it():
    r = _run_in_process('bench_decision_latency.py', '--map', 'simple_case', '--num-robots', '2', '--policy',
                        'baseline:optimistic', '--lookahead-samples', '2', '--decisions', '3', '--max-episodes', '2')
    out = json.loads(r.stdout)
    assert r.returncode == 0 and out['lookahead_samples'] == 2 and out['decisions'] >= 3


def test_trial_lookahead_resumes_a_partial_record_exactly(tmp_path):
    out = tmp_path / 'rec.json'
    args = ('--map', 'simple_case', '--policy', 'baseline:optimistic', '--episodes', '6', '--eval-batch', '4',
            '--samples', '2', '--horizon', '20', '--out', str(out))
    assert _run_in_process('trial_lookahead.py', *args).returncode == 0
    full = json.loads(out.read_text())
    assert full['complete'] and full['episodes_done'] == 6 and sorted(full['capture_times']) == ['0', '1']
    assert full['benchmark_methods_same_episodes'] == {}      # simple_case is not in the benchmark
    part = dict(full, capture_times={'0': full['capture_times']['0']}, complete=False)
    out.write_text(json.dumps(part))                       # as if stopped after the first batch
    assert _run_in_process('trial_lookahead.py', *args).returncode == 0
    again = json.loads(out.read_text())
    assert again['capture_times'] == full['capture_times'] and again['lookahead'] == full['lookahead']


def test_trial_lookahead_extends_a_shorter_record_with_the_same_batches(tmp_path):
    out, fresh = tmp_path / 'rec.json', tmp_path / 'fresh.json'
    common = ('--map', 'simple_case', '--policy', 'baseline:optimistic', '--eval-batch', '4', '--samples', '2',
              '--horizon', '20')
    assert _run_in_process('trial_lookahead.py', *common, '--episodes', '4', '--out', str(out)).returncode == 0
    first = json.loads(out.read_text())['capture_times']['0']
    assert _run_in_process('trial_lookahead.py', *common, '--episodes', '8', '--out', str(out)).returncode == 0
    assert _run_in_process('trial_lookahead.py', *common, '--episodes', '8', '--out', str(fresh)).returncode == 0
    longer, direct = json.loads(out.read_text()), json.loads(fresh.read_text())
    assert longer['capture_times']['0'] == first and longer['episodes_done'] == 8 and longer['complete']
    assert longer['capture_times'] == direct['capture_times']


def test_lookahead_targets_are_judged_on_the_planners_same_episodes():
    rb = _load('run_benchmarks')
    row = lambda meth, ct, seed=None: {'map': 'm', 'team_size': 2, 'method': meth, 'seed': seed, 'capture_times': ct}
    # on the first 2 episodes the MILP's mean is 4 (its 1000-episode mean would be far higher)
    rows = [row('stage_lookahead', [3.0, 4.0], 0), row('stage_lookahead', [4.0, 5.0], 1),
            row('milp', [4.0, 4.0, 30.0, 30.0]), row('optimistic', [5.0, 5.0, 30.0, 30.0])]
    text = rb.lookahead_sentence(rows, rb.BenchConfig())
    assert text.startswith('STAGE + lookahead vs the MILP: at or below it in 1 of 1 configurations')
    assert 'm N=2 20 % below' in text and 'first 2 episodes' in text and 'seeds 0, 1' in text
    rows[2] = row('milp', [3.0, 3.0, 30.0, 30.0])                                    # now 4.0 > 3.0 +- 0
    assert 'above its CI in 1; m N=2 4.00 vs 3.00' in rb.lookahead_sentence(rows, rb.BenchConfig())
    assert rb.lookahead_sentence(rows[2:], rb.BenchConfig()) == ''


@pytest.mark.slow
def test_smoke_lookahead_row_runs_over_the_stage_policy_and_reruns_when_it_changes(tmp_path):
    out, pol = tmp_path / 'res', tmp_path / 'pol'
    args = ('--smoke', '--methods', 'optimistic', 'milp', 'stage', 'stage_lookahead', '--lookahead-episodes', '10',
            '--lookahead-samples', '2', '--out', str(out), '--policies', str(pol))
    r = _run('run_benchmarks.py', *args)
    assert r.returncode == 0, r.stderr[-2000:]
    raw = out / 'benchmarks_raw' / 'simple_case_n2_stage_lookahead_s0.json'
    la = json.loads(raw.read_text())
    assert la['episodes'] == 10 and la['lookahead_samples'] == 2 and la['policy'].endswith('stage_n2_s0.pt')
    md = (out / 'benchmarks.md').read_text()
    assert '## STAGE + lookahead against the planners' in md and 'STAGE + lookahead - MILP' in md
    assert 'STAGE + lookahead 10 per seed (2 graphs per move)' in md
    again = _run('run_benchmarks.py', *args)
    assert again.returncode == 0 and '0 configuration(s) to run, 4 already done' in again.stderr
    # a re-trained STAGE policy makes the lookahead over the old one stale: left out, then run again
    raw.write_text(json.dumps(dict(la, policy_sha256='0' * 64)))
    rb = _load('run_benchmarks')
    cfg, _ = rb.parse_args(list(args))
    assert not any(r['method'] == 'stage_lookahead' for r in rb.load_raw(cfg))
    third = _run('run_benchmarks.py', *args)
    assert third.returncode == 0 and '1 configuration(s) to run, 3 already done' in third.stderr
    assert json.loads(raw.read_text())['capture_times'] == la['capture_times']     # deterministic


def test_lookahead_without_its_stage_policy_is_left_for_later_not_a_crash(tmp_path):
    r = _run('run_benchmarks.py', '--smoke', '--methods', 'stage_lookahead', '--out', str(tmp_path / 'res'),
             '--policies', str(tmp_path / 'pol'))
    assert '0 configuration(s) to run, 0 already done' in r.stderr, r.stderr
    assert '1 lookahead configuration(s) left for later' in r.stderr and 'simple_case N=2 s0' in r.stderr
    assert r.returncode == 1 and 'no results' in r.stderr and 'Traceback' not in r.stderr


TRIAL_DISTILL_BAD = [
    ([], '--policy must be a trained checkpoint'),
    (['--policy', 'policies/simple_case/p05.pt', '--rounds', '0'], '--rounds must be >= 1'),
    (['--policy', 'policies/simple_case/p05.pt', '--lr', '0'], '--lr must be > 0'),
    (['--policy', 'policies/simple_case/p05.pt', '--min-gain', '-1'], '--min-gain must be >= 0'),
    (['--policy', 'policies/simple_case/p05.pt', '--anchor-kl', '-0.5'], '--anchor-kl must be >= 0'),
    (['--policy', 'policies/simple_case/p05.pt', '--map', 'no_such_map'], 'no_such_map'),
    (['--policy', 'policies/simple_case/p05.pt', '--map', 'office'], 'trained for map'),
]


@pytest.mark.parametrize('args,needle', TRIAL_DISTILL_BAD)
def test_trial_distill_bad_flags_one_line(args, needle, tmp_path):
    r = _run_in_process('trial_distill.py', *args, '--out', str(tmp_path / 'rec.json'))
    _check_bench_speed_bad_flag(r, needle)
    assert not os.listdir(tmp_path)


def test_trial_distill_keeps_the_best_validated_round_and_saves_it_with_a_card(tmp_path):
    out = tmp_path / 'rec.json'
    r = _run_in_process('trial_distill.py', '--map', 'simple_case', '--horizon', '20', '--policy',
                        'policies/simple_case/p05.pt', '--rounds', '2', '--demo-episodes', '8', '--steps', '3',
                        '--val-episodes', '40', '--episodes', '40', '--eval-batch', '20', '--samples', '2',
                        '--out', str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    rec = json.loads(out.read_text())
    assert [c['round'] for c in rec['curve']] == [0, 1, 2] and rec['curve'][1]['rows'] > 0
    assert rec['kept_round'] == min(range(3), key=lambda k: (rec['curve'][k]['val'], k))
    card = json.loads((tmp_path / 'rec_actor.json').read_text())
    assert (tmp_path / 'rec_actor.pt').exists() and card['kept_round'] == rec['kept_round']
    assert rec['command'].startswith('python scripts/trial_distill.py')
    assert rec['paired_difference']['mean'] == pytest.approx(rec['distilled']['mean'] - rec['base']['mean'])


DISTILL_TINY = ['--map', 'simple_case', '--horizon', '20', '--policy', 'policies/simple_case/p05.pt', '--rounds', '2',
                '--demo-episodes', '8', '--steps', '3', '--val-episodes', '40', '--episodes', '40', '--eval-batch', '20',
                '--samples', '2']


@pytest.mark.slow
def test_trial_distill_resumes_after_its_last_round_as_if_never_interrupted(tmp_path, monkeypatch):
    whole = tmp_path / 'whole.json'
    assert _run_in_process('trial_distill.py', *DISTILL_TINY, '--out', str(whole)).returncode == 0
    from stage_planner.learning.train import Trainer
    real, calls = Trainer.cloning_steps, []

    def dies_in_round_2(self, steps, **anchor):
        calls.append(steps)
        if len(calls) == 2:
            raise RuntimeError('killed')
        return real(self, steps, **anchor)
    monkeypatch.setattr(Trainer, 'cloning_steps', dies_in_round_2)
    out = tmp_path / 'cut.json'
    with pytest.raises(RuntimeError, match='killed'):
        _run_in_process('trial_distill.py', *DISTILL_TINY, '--out', str(out))
    assert (tmp_path / 'cut.json.rounds.pt').exists() and not out.exists()
    monkeypatch.setattr(Trainer, 'cloning_steps', real)
    # other flags than the interrupted run's: refused, the saved rounds kept
    r = _run_in_process('trial_distill.py', *DISTILL_TINY, '--steps', '4', '--out', str(out))
    assert r.returncode == 2 and 'holds an interrupted run with other flags (steps)' in r.stderr
    r = _run_in_process('trial_distill.py', *DISTILL_TINY, '--out', str(out))
    assert r.returncode == 0 and 'resuming after round 1' in r.stderr, r.stderr[-1500:]
    a, b = json.loads(whole.read_text()), json.loads(out.read_text())
    assert [c['val'] for c in b['curve']] == [c['val'] for c in a['curve']]
    assert b['distilled'] == a['distilled'] and not (tmp_path / 'cut.json.rounds.pt').exists()


def test_a_configuration_another_run_finished_meanwhile_is_read_not_run(tmp_path, monkeypatch):
    rb = _load('run_benchmarks')
    cfg, _ = rb.parse_args(['--smoke', '--methods', 'optimistic', '--out', str(tmp_path), '--policies', str(tmp_path)])
    first = rb.run_task(cfg, 'simple_case', 2, 'optimistic', None)
    import stage_planner.core.evaluate as ev
    monkeypatch.setattr(ev, 'evaluate', lambda *a, **k: pytest.fail('evaluated again'))
    again = rb.run_task(cfg, 'simple_case', 2, 'optimistic', None)
    assert again['capture_times'] == list(first['capture_times']) and again['total_s'] == 0.0


@pytest.mark.slow
def test_bench_speed_times_training_updates_with_two_workers():
    bs = _load('bench_speed')
    r = bs.trainer_throughput('simple_case', 1, os.path.join(REPO, 'ros2_ws', 'src', 'stage_planner', 'config',
                                                             'train_simple_case.yaml'), batch=4, workers=2)
    assert r['workers'] == 2 and r['batch'] == 4 and r['updates'] == 1 and r['s_per_update'] > 0
    assert r['env_steps'] > 0


def test_fresh_report_reproduces_a_row_only_when_the_lists_agree():
    cf = _load('check_fresh_seed')
    rng = np.random.default_rng(3)
    bench = [rng.integers(1, 30, 400).astype(float) for _ in range(2)]

    def rows_and_fresh(shift):
        rows, fresh = [], {}
        for seed, ct in enumerate(bench):
            pol = f'policies/m/stage_n2_s{seed}.pt'
            rows.append({'map': 'm', 'team_size': 2, 'method': 'stage', 'seed': seed, 'policy': pol,
                         'episodes': 400, 'capture_times': ct.tolist(), 'mean_capture_time': float(ct.mean()),
                         'capture_rate': 1.0, 'total_s': 1.0})
            f = rng.permutation(ct) + shift               # another list of the same difficulty, moved by shift
            fresh[pol] = {'mean_capture_time': float(f.mean()), 'ci95': 1.96 * f.std(ddof=1) / 20,
                          'capture_times': f.tolist()}
        return rows, fresh
    for shift, word in ((0.0, 'yes'), (3.0, '**no**')):
        rows, fresh = rows_and_fresh(shift)
        md = cf.report(cf.FreshConfig(), rows, {}, fresh, 'cmd')
        (line,) = [ln for ln in md.split('## Each policy')[0].splitlines() if ln.startswith('| m | 2 | stage | 2 |')]
        assert line.split(' | ')[8] == word, line
        assert f'{1 if word == "yes" else 0} of 1 rows reproduced' in md


def test_reduced_reasons_judge_the_results_kept_not_the_invocations():
    bench = _load('run_benchmarks')
    cfg = bench.BenchConfig()
    milp_cfg = {'horizon': 8, 'time_limit': 1.0, 'mip_gap': 0.1}
    agg, rows = [], []
    for m in bench.FULL['maps']:
        for N in bench.FULL['team_sizes']:
            for meth in bench.METHODS:
                agg.append({'map': m, 'team_size': N, 'method': meth, 'episodes_per_seed': 1000,
                            'seeds': 3 if meth in bench.LEARNED else ''})
                if meth == 'milp':
                    rows.append({'map': m, 'team_size': N, 'method': 'milp', 'milp': {'config': dict(milp_cfg)}})
    assert bench.reduced_reasons(cfg, rows, agg) == []                       # the full grid
    short = [dict(a, seeds=2) if (a['map'], a['team_size'], a['method']) == ('museum', 4, 'structure_blind') else a
             for a in agg]
    why = bench.reduced_reasons(cfg, rows, short)
    assert len(why) == 1 and '1 of 40 configurations' in why[0] and 'museum N=4 structure-blind' in why[0]
    rows[0]['milp']['config']['time_limit'] = 0.15
    why = bench.reduced_reasons(cfg, rows, agg)
    assert len(why) == 1 and 'MILP options' in why[0] and 'office N=2' in why[0]
    assert 'training config' in bench.reduced_reasons(bench.BenchConfig(train_minutes=2.5), [], agg)[0]


def test_episode_list_is_what_the_evaluator_plays(tmp_path):
    """episode_list: the first K episodes are a prefix of a longer list; the non-vulnerable edges are
    passable; an episode whose target starts on a robot is captured at t = 0 in evaluate() and no
    other one is (TINY_MAP with the robot's start in the target prior)."""
    from topo_map.loader import load_map
    from stage_planner.core.evaluate import episode_list, evaluate
    from stage_planner.planners.baselines import BASELINES
    mp = tmp_path / 'tiny.yaml'
    mp.write_text(TINY_MAP.replace('target_prior: {3: 0.5, 5: 0.5}', 'target_prior: {1: 0.3, 3: 0.4, 5: 0.3}'))
    topo = load_map(str(mp))
    start, passable = episode_list(topo, 60, 7, 25)
    s2, p2 = episode_list(topo, 30, 7, 25)
    vul = topo.vulnerable_mask()
    assert start.shape == (60,) and passable.shape == (60, len(vul))
    assert (s2 == start[:30]).all() and (p2 == passable[:30]).all()
    assert passable[:, ~vul].all() and not passable[:, vul].all()
    res = evaluate(topo, BASELINES['optimistic'](), 60, 7, 25)
    on_robot = np.isin(start, topo.robot_start_indices())
    assert 0 < on_robot.sum() < 60 and ((res.capture_times == 0) == on_robot).all()


@pytest.mark.parametrize('args, needle', [(['--episodes', 'x'], "--episodes: invalid int value: 'x'"),
                                          (['--out', 'NOWHERE'], 'no benchmark results in'),
                                          (['--out', 'PLANNERS_ONLY'], 'has both STAGE and MILP results')])
def test_breakdown_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    raw = tmp_path / 'planners' / 'benchmarks_raw'
    raw.mkdir(parents=True)
    row = {'map': 'office', 'team_size': 2, 'method': 'optimistic', 'seed': None, 'episodes': 2,
           'capture_times': [10, 30], 'capture_rate': 0.5, 'mean_capture_time': 20.0, 'total_s': 1.0}
    (raw / 'office_n2_optimistic.json').write_text(json.dumps(row))
    args = [{'NOWHERE': str(tmp_path / 'none'), 'PLANNERS_ONLY': str(tmp_path / 'planners')}.get(a, a) for a in args]
    r = main_in_process(_load('benchmark_breakdown').main, args)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / 'planners' / 'benchmark_breakdown.md').exists()


def test_move_reversals_counts_on_the_evaluators_episodes(tmp_path):
    """move_reversals.py plays the evaluator's list: the optimistic planner's mean capture time there
    is evaluate()'s on the same episodes; a rerun reads its JSON instead of playing again; a bad flag
    is one line, exit 2, nothing written."""
    mr = _load('move_reversals')
    out = tmp_path / 'mr.md'
    args = ['--maps', 'simple_case', '--team-sizes', '2', '--episodes', '60', '--policies', str(tmp_path), '--out', str(out)]
    r = main_in_process(mr.main, args)
    assert r.returncode == 0, r.stderr[-2000:]
    runs = json.loads((tmp_path / 'mr.json').read_text())
    opt = runs['simple_case|2|baseline:optimistic|60']
    from stage_planner.core.evaluate import evaluate
    from stage_planner.planners.baselines import BASELINES
    from topo_map.loader import ScenarioOverrides, load_map
    ev = evaluate(load_map('simple_case', ScenarioOverrides(num_robots=2, horizon=30)), BASELINES['optimistic'](), 60, 7, 50)
    assert opt['mean_capture_time'] == pytest.approx(ev.mean_capture_time)
    assert 0 <= opt['reversals'] <= opt['moves'] and opt['moves'] > 0
    assert '| simple_case | 2 | baseline:optimistic |' in out.read_text()
    again = main_in_process(mr.main, args)
    assert again.returncode == 0 and 'reversed' not in again.stderr            # nothing played again
    bad = main_in_process(mr.main, ['--episodes', '0', '--out', str(tmp_path / 'bad.md')])
    assert bad.returncode == 2 and bad.stderr.count('\n') == 1 and '--episodes must be >= 1' in bad.stderr
    assert not (tmp_path / 'bad.md').exists()


BC_CEILING_BAD = [
    (['--map', 'simple_case', '--steps', '-1'], '--steps must be >= 0'),
    (['--map', 'simple_case', '--eval-every', '0'], '--eval-every must be >= 1'),
    (['--map', 'simple_case', '--lr', '0'], '--lr must be > 0'),
    (['--map', 'no_such_map'], 'no_such_map'),
    (['--map', 'simple_case', '--num-robots', '0'], 'num'),
    (['--map', 'simple_case', '--bogus'], '--bogus'),
]


@pytest.mark.parametrize('args,needle', BC_CEILING_BAD)
def test_bc_ceiling_bad_flags_one_line(args, needle, tmp_path):
    out = tmp_path / 'rec.json'
    _check_bench_speed_bad_flag(_run_in_process('bc_ceiling.py', *args, '--out', str(out)), needle)
    assert not out.exists()


def test_bc_ceiling_writes_its_curve_and_the_teachers_record(tmp_path):
    out = tmp_path / 'rec.json'
    r = _run_in_process('bc_ceiling.py', '--map', 'simple_case', '--demo-episodes', '4', '--steps', '2',
                        '--eval-every', '1', '--episodes', '10', '--eval-seed', '11', '--out', str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    rec = json.loads(out.read_text())
    assert [c['step'] for c in rec['curve']] == [0, 1, 2] and rec['eval_seed'] == 11
    assert rec['teacher']['rows'] == rec['demo_rows'] > 0 and rec['teacher']['solves'] > 0
