"""What machine a figure came from: written into model cards, results files and reports."""
from __future__ import annotations

import os
import platform
import shlex
import subprocess
import sys


def cpu_model() -> str:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def git_commit(where: str = '') -> str:
    """HEAD of the checkout holding ``where`` (default: this package), with ``-dirty`` when tracked
    files differ from it (``unknown`` outside a git checkout): which code made a figure. Take it when
    the work starts: a commit made while a long run goes on is not the code that ran."""
    here = where or os.path.dirname(os.path.abspath(__file__))

    def git(*args):
        return subprocess.run(['git', *args], cwd=here, capture_output=True, text=True, timeout=5).stdout.strip()
    try:
        head = git('rev-parse', 'HEAD')
        if not head:
            return 'unknown'
        return head + ('-dirty' if git('status', '--porcelain', '--untracked-files=no') else '')
    except Exception:
        return 'unknown'


def invocation(script: str, argv=None) -> str:
    """The command line that ran ``scripts/<script>`` (``argv``: its arguments, default ``sys.argv[1:]``),
    as a report quotes it."""
    return ' '.join(['python', f'scripts/{script}'] + [shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)])


def limit_threads(n: int) -> None:
    """Run this process's numeric work on ``n`` threads: torch's intra-op pool and the native pools
    under numpy and torch (OpenBLAS, MKL, OpenMP). ``torch.set_num_threads`` alone leaves numpy's
    BLAS at one thread per core, and two jobs sharing the cores then spin against each other.
    Does not import torch: a process that never loads a network (planners only) does not pay for
    it; if torch comes later, it starts with ``n`` threads (OpenMP reads the variables then)."""
    from threadpoolctl import threadpool_limits
    if 'torch' in sys.modules:
        sys.modules['torch'].set_num_threads(n)
    else:
        for var in ('OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
            os.environ[var] = str(n)
    threadpool_limits(limits=n)


def die_with_parent() -> None:
    """Pool-worker initializer: end this process when the process that started it ends, however it
    ends (a stopped sweep's workers would otherwise finish their tasks and write results nobody
    asked for). Linux only (``prctl(PR_SET_PDEATHSIG)``); elsewhere a no-op."""
    import ctypes
    import signal
    if not sys.platform.startswith('linux'):
        return
    parent = os.getppid()
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:   # the parent died before the call: nobody is left to signal us
        os._exit(1)


def machine_info() -> dict:
    """nproc, CPU model, Python, platform, load average now, torch version and threads."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    import torch
    return {'nproc': os.cpu_count(), 'cpu_model': cpu_model(), 'python': platform.python_version(),
            'platform': platform.platform(), 'loadavg': load, 'torch': torch.__version__,
            'torch_threads': torch.get_num_threads()}


def describe(info: dict = None) -> str:
    """One line for a report, e.g. '2 cores, Intel(R) Xeon(R) Processor, Python 3.12.1'."""
    info = info or machine_info()
    return f'{info["nproc"]} cores, {info["cpu_model"]}, Python {info["python"]}'
