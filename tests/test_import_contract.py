"""The import contract of the workspace, checked statically on every module's import statements
(module-level AND function-level, so a lazy import cannot hide a cycle or a forbidden edge).

* no cycle between modules, and packages depend one way: stage_msgs_py <- topo_map <- stage_planner,
  sim_bridge; sim_bridge uses only stage_planner.core (the episode contract it shares with the
  trainer), and only stage_planner's deployment layers (bringup/, demo/) host sim_bridge's nodes;
* stage_planner's layers import downwards only:
  core < planners < learning < registry < runtime < ros < bringup < cli, demo;
* the trainer (learning.train, and learning.distill, its last stage, which drives it) is imported
  only by entry points (cli/);
* rclpy is reachable only from ros/ and bringup/ (stage_planner), map_server_node/report_edge
  (topo_map), the ROS helpers of stage_msgs_py and sim_bridge's nodes;
* nothing in sim_bridge reaches torch.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from typing import Dict, List, Set

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG_DIRS = {'stage_msgs_py': 'ros2_ws/src/stage_msgs_py/stage_msgs_py', 'topo_map': 'ros2_ws/src/topo_map/topo_map',
            'stage_planner': 'ros2_ws/src/stage_planner/stage_planner', 'sim_bridge': 'sim_bridge/sim_bridge'}
PKG_RANK = {'stage_msgs_py': 0, 'topo_map': 1, 'stage_planner': 2, 'sim_bridge': 2}
CROSS = {('sim_bridge', 'stage_planner'): ('stage_planner.core.',),          # importer pkg, imported pkg
         ('stage_planner', 'sim_bridge'): ('stage_planner.bringup.', 'stage_planner.demo.')}
LAYER_RANK = {'core': 0, 'planners': 1, 'learning': 2, 'registry': 3, 'runtime': 4, 'ros': 5, 'bringup': 6,
              'cli': 7, 'demo': 7}
ROS_ALLOWED = ('stage_planner.ros.', 'stage_planner.bringup.', 'stage_planner.demo.', 'topo_map.map_server_node',
               'topo_map.report_edge', 'stage_msgs_py.qos', 'stage_msgs_py.ros', 'stage_msgs_py.node_runner',
               'sim_bridge.sim_node', 'sim_bridge.mission_watch_node', 'sim_bridge.bag_writer')
TRAINER = 'stage_planner.learning.train'
TRAINER_STAGES = {TRAINER, 'stage_planner.learning.distill'}   # the trainer and its last stage, which runs it


def module_files(root: str) -> Dict[str, str]:
    """module name -> file, for every package of :data:`PKG_DIRS` under ``root``."""
    out = {}
    for pkg, rel in PKG_DIRS.items():
        base = os.path.join(root, rel)
        for dirpath, _dirs, files in os.walk(base):
            for f in files:
                if f.endswith('.py'):
                    parts = os.path.relpath(os.path.join(dirpath, f), base)[:-3].split(os.sep)
                    if parts[-1] == '__init__':
                        parts = parts[:-1]
                    out['.'.join([pkg] + parts)] = os.path.join(dirpath, f)
    return out


def imports_of(name: str, path: str, known: Set[str]) -> Set[str]:
    """Every module ``name`` imports (project modules resolved to the longest known prefix;
    third-party ones by their top-level name)."""
    tree = ast.parse(open(path, encoding='utf-8').read(), path)
    is_pkg = path.endswith('__init__.py')
    here = name if is_pkg else name.rsplit('.', 1)[0]
    targets = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                pkg = here.split('.')
                pkg = pkg[:len(pkg) - (node.level - 1)]
                base = '.'.join(pkg + ([base] if base else []))
            targets.append(base)
            targets += [f'{base}.{a.name}' for a in node.names]
    out = set()
    for t in targets:
        if t.split('.')[0] in PKG_DIRS:
            parts = t.split('.')
            while parts and '.'.join(parts) not in known:
                parts.pop()
            if parts and '.'.join(parts) != name:
                out.add('.'.join(parts))
        elif t:
            out.add(t.split('.')[0])
    return out


def layer(mod: str) -> str:
    parts = mod.split('.')
    return parts[1] if len(parts) > 1 else ''


def check(root: str) -> List[str]:
    """Every violation of the contract under ``root`` (empty: the contract holds)."""
    files = module_files(root)
    graph = {m: imports_of(m, p, set(files)) for m, p in files.items()}
    bad = []
    for m, deps in graph.items():
        for d in deps:
            if d not in files:
                continue
            pm, pd = m.split('.')[0], d.split('.')[0]
            if (pm, pd) == ('sim_bridge', 'stage_planner'):
                if not d.startswith(CROSS[pm, pd]):
                    bad.append(f'{m} imports {d}: sim_bridge may use only stage_planner.core')
            elif (pm, pd) == ('stage_planner', 'sim_bridge'):
                if not m.startswith(CROSS[pm, pd]):
                    bad.append(f'{m} imports {d}: only stage_planner.bringup/demo host sim_bridge nodes')
            elif PKG_RANK[pd] > PKG_RANK[pm]:
                bad.append(f'{m} imports {d}: package {pm} must not depend on {pd}')
            if pm == pd == 'stage_planner' and layer(m) in LAYER_RANK and layer(d) in LAYER_RANK \
                    and LAYER_RANK[layer(d)] > LAYER_RANK[layer(m)]:
                bad.append(f'{m} imports {d}: layer {layer(m)} must not depend on {layer(d)}')
            if d in TRAINER_STAGES and not (m.startswith('stage_planner.cli.') or m in TRAINER_STAGES):
                bad.append(f'{m} imports {d}: only entry points (stage_planner.cli) import the trainer')
    # cycles (depth-first search over project modules)
    state: Dict[str, int] = {}
    stack: List[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if d not in files:
                continue
            if state.get(d) == 1:
                bad.append('import cycle: ' + ' -> '.join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2
    for m in sorted(graph):
        if m not in state:
            visit(m)
    # what each module reaches
    reach: Dict[str, Set[str]] = {}

    def closure(m):
        if m not in reach:
            reach[m] = set()
            todo, seen = [m], {m}
            while todo:
                x = todo.pop()
                for d in graph.get(x, ()):
                    if d not in seen:
                        seen.add(d)
                        todo.append(d)
            reach[m] = seen
        return reach[m]
    for m in graph:
        r = closure(m)
        if 'rclpy' in r and not m.startswith(ROS_ALLOWED):
            bad.append(f'{m} reaches rclpy: only ROS adapters may ({", ".join(ROS_ALLOWED)})')
        if m.startswith('sim_bridge') and 'torch' in r:
            bad.append(f'{m} reaches torch: the simulator must not')
    return sorted(set(bad))


def test_contract_holds():
    assert check(ROOT) == []


@pytest.mark.parametrize('where, line, words', [
    ('ros2_ws/src/stage_planner/stage_planner/core/env.py', 'import rclpy', 'reaches rclpy'),
    ('ros2_ws/src/stage_planner/stage_planner/core/env.py', 'from stage_planner.learning import gat', 'layer core'),
    ('ros2_ws/src/stage_planner/stage_planner/learning/actor.py',
     'def f():\n    from stage_planner.learning.checkpoint import load_policy', 'import cycle'),
    ('ros2_ws/src/stage_planner/stage_planner/runtime/planner_core.py',
     'from stage_planner.learning.train import Trainer', 'only entry points'),
    ('ros2_ws/src/stage_msgs_py/stage_msgs_py/codec.py', 'import topo_map.loader', 'package stage_msgs_py'),
    ('sim_bridge/sim_bridge/sim_core.py', 'import stage_planner.registry', 'only stage_planner.core'),
    ('sim_bridge/sim_bridge/sim_core.py', 'import stage_planner.core.evaluate\nimport torch', 'reaches torch'),
    ('ros2_ws/src/stage_planner/stage_planner/runtime/planner_core.py', 'import sim_bridge.sim_core',
     'only stage_planner.bringup/demo'),
])
def test_contract_catches_a_forbidden_import(tmp_path, where, line, words):
    for rel in PKG_DIRS.values():
        shutil.copytree(os.path.join(ROOT, rel), tmp_path / rel)
    with open(tmp_path / where, 'a') as f:
        f.write('\n' + line + '\n')
    assert any(words in v for v in check(str(tmp_path))), check(str(tmp_path))


def test_sim_bridge_loads_without_torch():
    code = 'import sys, sim_bridge.sim_core, sim_bridge.sim_node; sys.exit(int("torch" in sys.modules))'
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0


def test_planner_node_with_a_rule_based_planner_loads_without_torch():
    # torch takes seconds to import: a planner node (or a restarted one) running a shipped planner
    # does not wait for it; a checkpoint brings it in when it is loaded
    code = ('import sys, stage_planner.ros.planner_node, stage_planner.registry as r; from topo_map.loader import load_map; '
            'r.resolve("baseline:optimistic", load_map("office")); sys.exit(int("torch" in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0
