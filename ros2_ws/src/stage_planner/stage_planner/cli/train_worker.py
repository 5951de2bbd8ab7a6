"""``python -m stage_planner.cli.train_worker RANK WORLD RENDEZVOUS JOB.pkl``: one of the extra
processes of a data-parallel training (``TrainConfig.workers > 1``), started by
:class:`stage_planner.learning.parallel.Processes`; not a command for users."""
from __future__ import annotations

import os
import pickle
import sys
import traceback
from typing import List, Optional

from stage_planner.core.machine import limit_threads
from stage_planner.learning.parallel import WorkerError, join
from stage_planner.learning.train import Trainer


def run(rank: int, world: int, path: str, cfg, topo) -> None:
    """Process ``rank >= 1``: the updates process 0 asks for, then the end-of-training check."""
    limit_threads(max(1, cfg.threads))
    open(f'{path}.ready{rank}', 'w').close()          # imports done: process 0 may join now
    group = join(rank, world, path)
    import torch.distributed as dist
    try:
        tr = Trainer(cfg, topo, group)
        tr.pretrain()
        k = 0
        while group.go():
            tr.update(k)
            k += 1
        group.finish(tr.actor, tr.critic)
    except WorkerError:
        pass          # process 0 stopped: it reports why
    finally:
        dist.destroy_process_group()


def main(argv: Optional[List[str]] = None) -> int:
    rank, world, path, job = argv if argv is not None else sys.argv[1:]
    with open(job, 'rb') as f:
        d = pickle.load(f)
    try:
        run(int(rank), int(world), path, d['cfg'], d['topo'])
    except Exception:
        print(f'stage-train: training process {rank} failed:\n{traceback.format_exc()}', file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == '__main__':
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # no interpreter finalization: gloo's threads can still hold work objects then, and releasing
    # them without the interpreter aborts the process (SIGABRT) although training ended well
    os._exit(code)
