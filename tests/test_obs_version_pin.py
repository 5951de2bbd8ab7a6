"""Pins what a trained actor reads (OBS_VERSION 1: the observation plus the belief-distance and
team-distance channels of ``learned_policy.obs_tensors``) on fixed states of two shipped maps.

If this fails, the actor input changed: every committed checkpoint was trained on the old input.
Bump ``observation.OBS_VERSION`` (old checkpoints are then refused with a clear message), retrain,
and update PINS together with the version. Values are rounded to 1e-5 before hashing.
"""
import hashlib

import numpy as np
import pytest

from topo_map.loader import ScenarioOverrides, load_map

PINS = {  # OBS_VERSION -> state name -> sha256 of the rounded arrays
    1: {'simple_case_t0': '43c35a07dd63d104e65a0e6316f5f4c66dbf77a64412aae1d311240fc74810b0',
        'simple_case_t4': '27f6351fc8b398339cf8287ad1dd312d6d5b2f0a689c570f4919c10db8c862cc',
        'office_n3_t0': 'c2e06615ba56e049f609d538c78279c80b1e90cf657597fbb5e25e8cb60abc10'},
}


def _digest(ot) -> str:
    h = hashlib.sha256()
    for k in sorted(ot):
        a = np.round(ot[k].numpy().astype(np.float64), 5)
        h.update(k.encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def _states():
    from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=0.5))
    env = SearchEnv(topo, EnvConfig(batch_size=1, seed=0))
    obs = env.reset(Scenario.from_ids(topo, passable=[(3, 16)], target=17, seed=0))
    yield 'simple_case_t0', obs
    routes = ((6, 7, 6, 3), (5, 8, 9, 10))   # node ids per step: (3, 16) revealed passable at node 3
    for step in range(4):
        a = np.zeros((1, len(routes)), np.int64)
        for i, route in enumerate(routes):
            want = topo.index(route[step])
            a[0, i] = int(np.flatnonzero((obs.action_nodes[0, i] == want) & obs.action_mask[0, i])[0])
        obs, _, _, _ = env.step(a)
    yield 'simple_case_t4', obs
    office = load_map('office', ScenarioOverrides(num_robots=3))
    yield 'office_n3_t0', SearchEnv(office, EnvConfig(batch_size=2, seed=1)).reset()


@pytest.fixture(scope='module')
def states():
    return dict(_states())


@pytest.mark.parametrize('name', ['simple_case_t0', 'simple_case_t4', 'office_n3_t0'])
def test_actor_input_is_pinned_for_this_obs_version(states, name):
    from stage_planner.learning.learned_policy import obs_tensors
    from stage_planner.core.observation import OBS_VERSION
    obs = states[name]
    got = _digest(obs_tensors(obs, team_distance=True))
    want = PINS.get(OBS_VERSION, {}).get(name)
    assert got == want, (f'actor input for {name} changed under OBS_VERSION {OBS_VERSION} (digest {got}): '
                         'bump OBS_VERSION, retrain the committed policies and update PINS')
