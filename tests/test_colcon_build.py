"""The three ament_python packages and sim_bridge build with colcon (as on a robot with Jazzy)."""
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = {'topo_map', 'stage_msgs_py', 'stage_planner', 'sim_bridge'}


@pytest.mark.slow
def test_colcon_build_accepts_every_package(tmp_path):
    colcon = shutil.which('colcon', path=os.path.dirname(sys.executable)) or shutil.which('colcon')
    assert colcon, 'colcon not installed in the venv (colcon-common-extensions in requirements.txt)'
    ws = tmp_path / 'ws'
    (ws / 'src').mkdir(parents=True)
    for d in ('ros2_ws/src/topo_map', 'ros2_ws/src/stage_msgs_py', 'ros2_ws/src/stage_planner', 'sim_bridge'):
        os.symlink(os.path.join(ROOT, d), ws / 'src' / os.path.basename(d))
    env = dict(os.environ, COLCON_HOME=str(tmp_path / 'colcon_home'), PYTHONDONTWRITEBYTECODE='1')
    p = subprocess.run([colcon, '--log-base', 'log', 'build', '--base-paths', 'src', '--event-handlers', 'console_cohesion-',
                        '--build-base', 'build', '--install-base', 'install'],
                       cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert f'Summary: {len(PACKAGES)} packages finished' in p.stdout, p.stdout[-2000:]
    for pkg in PACKAGES:
        share = ws / 'install' / pkg / 'share' / pkg
        assert (share / 'package.xml').is_file()
        assert (ws / 'install' / pkg / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
    assert (ws / 'install' / 'topo_map' / 'share' / 'topo_map' / 'maps' / 'office.yaml').is_file()
    assert (ws / 'install' / 'topo_map' / 'lib' / 'topo_map' / 'topo-map').is_file()
