"""The one resolver of policy specs: every tool that takes "a policy" (``stage-eval``, the planner
node, the lab demo, the benchmarks) turns its string into a :class:`~stage_planner.core.policy.Policy`
here.

Specs: ``baseline:NAME`` or ``NAME`` for a rule-based planner (:data:`BASELINES`), ``exact`` (the
exact optimum, stationary targets), ``milp`` (receding-horizon MILP, options in :class:`MilpConfig`),
a checkpoint path ``FILE.pt`` (with its model card ``FILE.json``), or the name of a shipped policy
relative to the policies directory, with or without ``.pt`` (``lab_demo/seed0``: the installed
``share/stage_planner/policies``, else the checkout's ``policies/``; any working directory).
"""
from __future__ import annotations

import os
from typing import List, Optional

from topo_map.map_model import TopoMap

from stage_planner.core.policy import BASELINE_PREFIX, Policy
from stage_planner.core.resources import PolicyNotFound, checkpoint_path, shipped_policies_line
from stage_planner.planners.baselines import BASELINES
from stage_planner.planners.exact import ExactError, ExactPolicy
from stage_planner.planners.milp_planner import MilpConfig, MilpPlanner

PLANNERS = ('exact', 'milp')


class PolicySpecError(ValueError):
    """A policy spec that names nothing loadable. ``str(err)`` is one line."""


def planner_names() -> List[str]:
    """Every name ``--baseline`` accepts."""
    return sorted(BASELINES) + list(PLANNERS)


def resolve(spec: str, topo: TopoMap, milp: Optional[MilpConfig] = None) -> Policy:
    """The policy ``spec`` names, for ``topo``. Raises :class:`PolicySpecError`."""
    if not isinstance(spec, str) or not spec:
        raise PolicySpecError(f"policy spec must be a checkpoint path or a planner name, got {spec!r}")
    name = spec[len(BASELINE_PREFIX):] if spec.startswith(BASELINE_PREFIX) else spec
    if name in BASELINES:
        return BASELINES[name]()
    if name == 'exact':
        try:
            return ExactPolicy(topo)
        except ExactError as e:
            raise PolicySpecError(f'exact: {e}') from None
    if name == 'milp':
        try:
            return MilpPlanner(topo, milp or MilpConfig())
        except ValueError as e:
            raise PolicySpecError(f'milp: {e}') from None
    path = policy_file(spec)
    from stage_planner.learning.checkpoint import CheckpointError, load_policy   # torch: only for a checkpoint
    try:
        return load_policy(path, topo)
    except CheckpointError as e:
        raise PolicySpecError(str(e)) from None


def policy_file(spec: str) -> Optional[str]:
    """The checkpoint file ``spec`` loads, None for a planner. Raises :class:`PolicySpecError`."""
    name = spec[len(BASELINE_PREFIX):] if spec.startswith(BASELINE_PREFIX) else spec
    if name in BASELINES or name in PLANNERS:
        return None
    known = f'one of {", ".join(planner_names())}'
    if not spec.startswith(BASELINE_PREFIX):
        try:
            return checkpoint_path(spec)
        except PolicyNotFound as e:
            if spec.endswith('.pt') or os.path.sep in spec:
                raise PolicySpecError(str(e)) from None
        known += f'; or a checkpoint FILE.pt or a shipped policy name; {shipped_policies_line()}'
    raise PolicySpecError(f'unknown planner {name!r} ({known})')
