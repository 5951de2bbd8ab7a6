"""Data-parallel training (stage_planner.learning.parallel): the split, the one-process identity,
the gradient of two processes = the full batch's, and a two-process training run."""
import os
import subprocess
import sys

import pytest
import torch

from stage_planner.learning import parallel
from stage_planner.learning.parallel import Group, Processes, WorkerError, share
from stage_planner.learning.train import train
from stage_planner.learning.train_config import TrainConfig
from topo_map.loader import load_map


def test_share_splits_every_item_once():
    for total in (1, 7, 64, 65):
        for world in range(1, min(total, 5) + 1):
            parts = [share(total, world, r) for r in range(world)]
            assert sum(parts) == total and max(parts) - min(parts) <= 1


def test_one_process_group_is_the_plain_computation():
    g = Group()
    x = torch.randn(37)
    assert torch.equal(g.mean(x), x.mean()) and torch.equal(g.std(x), x.std())
    assert g.weight(5) == 1.0 and g.sum(x) is x and g.go() and not g.go(False)
    lin = torch.nn.Linear(3, 2)
    lin(torch.randn(4, 3)).sum().backward()
    before = lin.weight.grad.clone()
    g.grads(lin.parameters())
    g.finish(lin)
    assert torch.equal(lin.weight.grad, before)


# each process: its rows of one fixed dataset, a mean loss scaled by Group.weight, summed gradients
_TWO = r'''
import sys, torch
from stage_planner.learning.parallel import join, share
rank, path, out, drift = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4] == '1'
g = join(rank, 2, path)
torch.manual_seed(0)
x, y = torch.randn(11, 3), torch.randn(11)
lo = sum(share(11, 2, r) for r in range(rank))
xs, ys = x[lo:lo + share(11, 2, rank)], y[lo:lo + share(11, 2, rank)]
lin = torch.nn.Linear(3, 1)
loss = ((lin(xs).squeeze(-1) - ys) ** 2).mean() * g.weight(len(xs))
loss.backward()
g.grads(lin.parameters())
stats = torch.stack([g.mean(ys), g.std(ys)])
if rank:
    assert not g.go()          # process 0's finish() says stop
if drift and rank:
    with torch.no_grad():
        lin.bias += 1e-3
import torch.distributed as dist
try:
    g.finish(lin)
except Exception as e:
    print(e, flush=True)
    dist.destroy_process_group()    # as train_worker does: a group left to finalization can abort the process
    sys.exit(3)
if rank == 0:
    torch.save({'grad': lin.weight.grad, 'stats': stats}, out)
dist.destroy_process_group()
'''


def test_two_processes_give_the_full_batch_gradient(tmp_path):
    script = tmp_path / 'two.py'
    script.write_text(_TWO)
    out, path = str(tmp_path / 'g.pt'), str(tmp_path / 'rdv')
    procs = [subprocess.Popen([sys.executable, str(script), str(r), path, out, '0']) for r in (0, 1)]
    assert [p.wait(timeout=60) for p in procs] == [0, 0]
    got = torch.load(out)
    torch.manual_seed(0)
    x, y = torch.randn(11, 3), torch.randn(11)
    lin = torch.nn.Linear(3, 1)
    ((lin(x).squeeze(-1) - y) ** 2).mean().backward()
    assert torch.allclose(got['grad'], lin.weight.grad, atol=1e-6)
    assert torch.allclose(got['stats'], torch.stack([y.mean(), y.std()]), atol=1e-6)


def test_processes_whose_models_differ_fail_at_the_end(tmp_path):
    script = tmp_path / 'two.py'
    script.write_text(_TWO)
    path = str(tmp_path / 'rdv')
    procs = [subprocess.Popen([sys.executable, str(script), str(r), path, str(tmp_path / 'g.pt'), '1'],
                              stdout=subprocess.PIPE, text=True) for r in (0, 1)]
    outs = [p.communicate(timeout=60)[0] for p in procs]
    assert [p.returncode for p in procs] == [3, 3]
    assert 'ended with different parameters (max difference 0.001' in outs[0], outs


def test_a_worker_that_dies_before_training_is_one_clear_error(monkeypatch):
    cfg = TrainConfig(map='simple_case', workers=2, updates=1).validate()
    monkeypatch.setattr(parallel.sys, 'executable', '/bin/false')
    with pytest.raises(WorkerError, match=r'training process 1 exited with code 1 before training started'):
        with Processes(cfg, load_map('simple_case')):
            pass
    assert not torch.distributed.is_initialized()


@pytest.mark.slow
def test_two_worker_training_keeps_the_models_identical():
    """train() with workers=2: both processes end with the same parameters (Group.finish checks and
    would raise), every update counts the whole batch, and the policy learns something."""
    cfg = TrainConfig.from_dict({'map': 'simple_case', 'passable_prob': 0.5, 'workers': 2, 'updates': 6,
                                 'batch_episodes': 16, 'eval_every': 3, 'eval_episodes': 100}).validate()
    res = train(cfg, load_map('simple_case'), progress=False, log=lambda s: None)
    assert res['updates_run'] == 6 and res['trainer'].episodes_done == 6 * 16
    assert res['trainer'].env.B == 8                    # this process's half of the batch
    assert len(res['curve']) == 3 and res['best_eval'].mean_capture_time <= res['curve'][0]['mean_capture_time']
    assert not torch.distributed.is_initialized()


@pytest.mark.slow
def test_two_workers_with_milp_cloning_dagger_and_anchor():
    """Every collective of the imitation phase (MILP demonstrations split over the processes, cloning
    steps, a DAgger round, the anchor KL, extra cross-entropy steps) pairs up: no hang, same models."""
    cfg = TrainConfig.from_dict({
        'map': 'simple_case', 'workers': 2, 'updates': 3, 'batch_episodes': 8, 'eval_every': 3, 'eval_episodes': 50,
        'imitation': 'milp', 'imitation_demo_episodes': 8, 'imitation_pretrain_steps': 3, 'dagger_rounds': 1,
        'anchor_kl': 0.1, 'imitation_steps': 2, 'imitation_updates': 2, 'milp_time_limit': 0.2,
        'critic_warmup': 1}).validate()
    res = train(cfg, load_map('simple_case'), progress=False, log=lambda s: None)
    assert res['updates_run'] == 3 and res['trainer'].anchor is not None
    assert 0 < len(res['trainer'].demo['teacher'])


def test_stage_train_with_a_dead_worker_is_one_line_exit_1(tmp_path, monkeypatch, capsys):
    from stage_planner.cli import train as train_cli
    monkeypatch.setattr(parallel.sys, 'executable', '/bin/false')
    out = tmp_path / 'x.pt'
    assert train_cli.main(['--map', 'simple_case', '--workers', '2', '--updates', '1', '--no-progress',
                           '--out', str(out)]) == 1
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == 'stage-train: training process 1 exited with code 1 before training started (see its message above)'
    assert not out.exists() and not torch.distributed.is_initialized()
