"""Fig. 3(b) on our map: with the trained p = 0.5 policy, the team's decision right after (3, 16) is
revealed differs between passable and blocked, and in each case the decision taken has the lower
expected capture time (exact planner Q) than the decision taken in the other case.

The paper's exact state (robot 1 probing at node 3 at t = 1) is not on our policies' path: on the
reconstructed map that probe is not optimal (docs in policies/simple_case/README.md), so the test
follows the committed policy to the step where the edge actually becomes known. The target is put
on node 17 (the far side), the only case where the decision matters.
"""
import os

import numpy as np

from topo_map.loader import ScenarioOverrides, load_map

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
POLICY = os.path.join(REPO, 'policies', 'simple_case', 'p05.pt')


def _decision_after_reveal(policy, topo, passable: bool):
    """(state at the first decision after the reveal, joint next nodes chosen there)."""
    from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
    env = SearchEnv(topo, EnvConfig(batch_size=1, seed=0))
    sc = Scenario.from_ids(topo, passable=[(3, 16)] if passable else [], blocked=[] if passable else [(3, 16)],
                           target=17, seed=0)
    obs = env.reset(sc)
    edge = env.static.vuln_rows[0]
    rng = np.random.default_rng(0)
    while not env.done.all():
        act = policy.act(obs, rng, greedy=True)
        if obs.status[0, edge] != 0:         # first decision with the edge known
            nxt = tuple(int(obs.action_nodes[0, i, act[0, i]]) for i in range(obs.action_nodes.shape[1]))
            return obs, nxt
        obs, _, _, _ = env.step(act)
    raise AssertionError('episode ended before (3,16) was revealed')


def test_team_decision_after_reveal_adapts_and_lowers_capture_time():
    from stage_planner.learning.checkpoint import load_policy
    from stage_planner.planners.exact import ExactPlanner
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=0.5))
    pol = load_policy(POLICY, topo)
    planner = ExactPlanner(topo)
    obs_p, dec_p = _decision_after_reveal(pol, topo, passable=True)
    obs_b, dec_b = _decision_after_reveal(pol, topo, passable=False)
    # same situation apart from the revealed status ...
    np.testing.assert_array_equal(obs_p.positions, obs_b.positions)
    assert obs_p.t[0] == obs_b.t[0]
    # ... and a different team decision
    assert dec_p != dec_b, (dec_p, dec_b)
    compared = 0
    for obs, mine, other in ((obs_p, dec_p, dec_b), (obs_b, dec_b, dec_p)):
        valid = [set(obs.action_nodes[0, i][obs.action_mask[0, i]].tolist()) for i in range(len(mine))]
        assert all(v in valid[i] for i, v in enumerate(mine))
        if not all(v in valid[i] for i, v in enumerate(other)):
            continue          # the other case's move is impossible here (e.g. across the blocked edge)
        pos, vst, cand, t = planner.state_from_obs(obs, 0)
        q_mine, q_other = planner._q(mine, vst, cand, t), planner._q(other, vst, cand, t)
        assert q_mine < q_other, (vst, mine, q_mine, other, q_other)
        compared += 1
    assert compared >= 1
