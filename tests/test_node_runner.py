"""stage_msgs_py.node_runner's ``python -m`` entry: the supervisor's way to start a node module."""
import os
import signal
import subprocess
import sys
import time

import pytest

SLOW = '''
import sys, time
print('importing', flush=True)
time.sleep(60)          # a node module still loading rclpy / torch


def main():
    return 0
'''
FAST = '''
import sys


def main():
    print('argv', sys.argv[1:], flush=True)
    return 7
'''


def _runner(tmp_path, *args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')]))
    return subprocess.Popen([sys.executable, '-m', 'stage_msgs_py.node_runner', *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_node_stopped_while_importing_exits_quietly(tmp_path, sig):
    (tmp_path / 'slow_node.py').write_text(SLOW)
    p = _runner(tmp_path, 'slow_node')
    try:
        assert p.stdout.readline().strip() == 'importing'
        time.sleep(0.2)
        p.send_signal(sig)
        out, err = p.communicate(timeout=30)
    finally:
        p.kill()
    assert p.returncode == 128 + sig and 'Traceback' not in err and err.strip() == '', err


def test_the_runner_passes_the_arguments_and_the_exit_code_of_main(tmp_path):
    (tmp_path / 'fast_node.py').write_text(FAST)
    p = _runner(tmp_path, 'fast_node', '--ros-args', '-p', 'x:=1')
    out, err = p.communicate(timeout=60)
    assert p.returncode == 7 and "argv ['--ros-args', '-p', 'x:=1']" in out, (out, err)


@pytest.mark.parametrize('module, needle', [('', 'usage'), ('os', 'has no main()')])
def test_the_runner_without_a_node_module_is_one_line(tmp_path, module, needle):
    p = _runner(tmp_path, *([module] if module else []))
    out, err = p.communicate(timeout=60)
    assert p.returncode == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
