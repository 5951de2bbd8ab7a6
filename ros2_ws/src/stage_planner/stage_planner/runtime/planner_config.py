"""What a planner's parameters point at: its map (with the scenario overrides) and its policy.

The parameters themselves (names, types, ranges, defaults) are :mod:`stage_planner.runtime.parameters`.
Every problem raises :class:`~stage_planner.runtime.parameters.ConfigError` (one line).
"""
from __future__ import annotations

from topo_map.loader import MapError, load_map, overrides_from_params

from stage_planner.registry import PolicySpecError, resolve
from stage_planner.runtime.parameters import ConfigError, PlannerConfig


def load_map_for(cfg: PlannerConfig):
    """The map with the config's scenario overrides. Raises :class:`ConfigError` (one line)."""
    ov = overrides_from_params(cfg.passable_prob, cfg.num_robots, cfg.horizon)
    try:
        topo = load_map(cfg.map, ov if ov.any() else None)
    except MapError as e:
        raise ConfigError(f'parameter map: {e}') from None
    if cfg.robot not in topo.robot_names:
        raise ConfigError(f'parameter robot: unknown robot {cfg.robot!r} '
                          f'(map {topo.name} has {", ".join(topo.robot_names)})')
    return topo


def load_policy_spec(spec: str, topo, lookahead_samples: int = 0):
    """The policy ``spec`` names (:func:`stage_planner.registry.resolve`), with the rollout lookahead
    over it when ``lookahead_samples`` > 0. Raises :class:`ConfigError`."""
    try:
        policy = resolve(spec, topo)
    except PolicySpecError as e:
        raise ConfigError(f'parameter policy: {e}') from None
    if lookahead_samples:
        from stage_planner.planners.lookahead import LookaheadPolicy
        policy = LookaheadPolicy(topo, policy, lookahead_samples)
    return policy
