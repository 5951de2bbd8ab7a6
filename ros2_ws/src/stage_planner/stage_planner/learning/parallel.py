"""Data-parallel training over several CPU processes (``TrainConfig.workers``).

Every process holds the same models and optimisers and rolls out its own share of the batch's
``B`` episodes (its own seeds); each loss is scaled by the process's share of the rows, so that the
gradients summed over the processes (one all-reduce per optimiser step, torch.distributed over
gloo) are the gradient of the loss over the whole batch. Then every process takes the same step and
the models stay identical. Batch statistics (advantage standardisation, the reach-weight mean) are
reduced over all processes too.

Process 0 is the caller of :func:`stage_planner.learning.train.train`: it evaluates, keeps the best
checkpoint and decides when to stop (:meth:`Group.go`). With one process (the default) every method
here is the plain single-process computation, bit for bit.
"""
from __future__ import annotations

import datetime
import os
import subprocess
import sys
import tempfile
from typing import Iterable, List, Optional

import torch

# a process waits this long for the others (process 0's periodic evaluations included)
TIMEOUT = datetime.timedelta(minutes=30)


class WorkerError(RuntimeError):
    """A training process failed or vanished; ``str`` is one line."""


def share(total: int, world: int, rank: int) -> int:
    """Process ``rank``'s part of ``total`` items split over ``world`` processes (parts differ by <= 1)."""
    return total // world + int(rank < total % world)


def seed_offset(rank: int) -> int:
    """Added to every seed of process ``rank``'s episodes (0 for process 0: one process trains as before)."""
    return 1_000_003 * rank


class Group:
    """The processes of one training run; ``world == 1``: no communication at all."""

    def __init__(self, rank: int = 0, world: int = 1):
        self.rank, self.world = rank, world
        self.finished = False

    def _reduce(self, x: torch.Tensor, op: str = 'SUM') -> torch.Tensor:
        import torch.distributed as dist
        try:
            dist.all_reduce(x, getattr(dist.ReduceOp, op))
        except RuntimeError as e:
            raise WorkerError(f'training process {self.rank}: another process failed or stopped '
                              f'({str(e).splitlines()[0][:160]})') from None
        return x

    def sum(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` summed over the processes (a new tensor; ``x`` itself for one process)."""
        return x if self.world == 1 else self._reduce(x.detach().clone())

    def weight(self, n: int) -> float:
        """This process's share ``n / total`` of rows counted on every process (1.0 alone): a loss
        that is a mean over its own ``n`` rows, times this, sums over processes to the global mean."""
        if self.world == 1:
            return 1.0
        total = float(self.sum(torch.tensor([float(n)]))[0])
        return n / total if total > 0 else 0.0

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        """Mean of every element of ``x`` on every process (``x.mean()`` alone)."""
        if self.world == 1:
            return x.mean()
        s = self.sum(torch.stack([x.detach().sum(), torch.tensor(float(x.numel()))]))
        return s[0] / s[1]

    def std(self, x: torch.Tensor) -> torch.Tensor:
        """Unbiased standard deviation of every element of ``x`` on every process (``x.std()`` alone)."""
        if self.world == 1:
            return x.std()
        d = x.detach().double()
        s = self.sum(torch.stack([d.sum(), (d * d).sum(), torch.tensor(float(x.numel()), dtype=torch.float64)]))
        var = (s[1] - s[0] * s[0] / s[2]) / (s[2] - 1)
        return var.clamp_min(0).sqrt().to(x.dtype)

    def grads(self, params: Iterable[torch.nn.Parameter]) -> None:
        """Sum every parameter's gradient over the processes (a missing gradient counts as zero)."""
        if self.world == 1:
            return
        ps: List[torch.nn.Parameter] = [p for p in params if p.requires_grad]
        flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in ps])
        self._reduce(flat)
        i = 0
        for p in ps:
            p.grad = flat[i:i + p.numel()].view_as(p).clone()
            i += p.numel()

    def same_start(self, *modules: torch.nn.Module) -> None:
        """Give every process process 0's parameters and buffers."""
        if self.world == 1:
            return
        import torch.distributed as dist
        with torch.no_grad():
            for m in modules:
                for t in list(m.parameters()) + list(m.buffers()):
                    dist.broadcast(t.data, 0)

    def go(self, more: bool = True) -> bool:
        """Process 0's decision whether another update follows (the others pass nothing)."""
        if self.world == 1:
            return more
        flag = torch.tensor([float(more) if self.rank == 0 else 0.0])
        return bool(self._reduce(flag)[0] > 0)

    def finish(self, *modules: torch.nn.Module) -> None:
        """End of training: process 0 tells the others to stop (:meth:`go`), then all check that their
        ``modules`` hold the same parameters (raises :class:`WorkerError` if not)."""
        if self.world == 1 or self.finished:
            return
        if self.rank == 0:
            self.go(False)
        self.finished = True
        flat = torch.cat([p.detach().reshape(-1) for m in modules for p in m.parameters()])
        lo, hi = self._reduce(flat.clone(), 'MIN'), self._reduce(flat.clone(), 'MAX')
        if not torch.equal(lo, hi):
            raise WorkerError(f'training processes ended with different parameters '
                              f'(max difference {float((hi - lo).max()):.3g}): their updates diverged')


def join(rank: int, world: int, path: str) -> Group:
    """This process as process ``rank`` of ``world`` (rendezvous file ``path``)."""
    import torch.distributed as dist
    dist.init_process_group('gloo', init_method='file://' + path, rank=rank, world_size=world, timeout=TIMEOUT)
    return Group(rank, world)


class Processes:
    """Context manager: starts processes 1..workers-1 (``python -m stage_planner.cli.train_worker``,
    so no caller's ``__main__`` is re-imported) and joins this one as process 0. With one worker
    nothing is started and ``group`` is the one-process :class:`Group`."""

    def __init__(self, cfg, topo):
        self.cfg, self.topo = cfg, topo
        self.group = Group()
        self.procs: list = []
        self._dir: Optional[tempfile.TemporaryDirectory] = None

    def __enter__(self) -> 'Processes':
        world = self.cfg.workers
        if world <= 1:
            return self
        import pickle
        import torch.distributed as dist
        if dist.is_initialized():
            raise WorkerError('workers > 1: this process already belongs to a torch.distributed group')
        self._dir = tempfile.TemporaryDirectory(prefix='stage_train_')
        job = os.path.join(self._dir.name, 'job.pkl')
        with open(job, 'wb') as f:
            pickle.dump({'cfg': self.cfg, 'topo': self.topo}, f)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))   # this process's imports
        path = os.path.join(self._dir.name, 'rendezvous')
        self.procs = [subprocess.Popen([sys.executable, '-m', 'stage_planner.cli.train_worker', str(r), str(world),
                                        path, job], env=env) for r in range(1, world)]
        try:
            self._wait_ready(path)
            self.group = join(0, world, path)
        except BaseException:
            self._stop(wait=0)
            raise
        return self

    def _wait_ready(self, path: str) -> None:
        """Until every worker has started (a worker that dies first is an error, not a hang)."""
        import time
        while True:
            for r, p in enumerate(self.procs, 1):
                if p.poll() is not None:
                    raise WorkerError(f'training process {r} exited with code {p.returncode} before training '
                                      f'started (see its message above)')
            if all(os.path.exists(f'{path}.ready{r}') for r in range(1, len(self.procs) + 1)):
                return
            time.sleep(0.05)

    def _stop(self, wait: float = 30) -> None:
        for p in self.procs:
            try:
                p.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self._dir is not None:
            self._dir.cleanup()

    def __exit__(self, *exc) -> None:
        if not self.procs:
            return
        import torch.distributed as dist
        dist.destroy_process_group()          # a worker still waiting (an error here) stops too
        self._stop()
        failed = [r for r, p in enumerate(self.procs, 1) if p.returncode != 0]
        if failed and exc[0] is None:
            raise WorkerError(f'training process(es) {failed} exited with an error (see its message above)')
