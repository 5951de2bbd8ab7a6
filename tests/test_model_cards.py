"""Every committed model card carries the stage-eval command that reproduces its number, and the
command does reproduce it exactly (two cards, by running it)."""
import glob
import importlib.util
import json
import os
import shlex

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CARDS = sorted(glob.glob(os.path.join(REPO, 'policies', '*', '*.json')))


def _recard():
    spec = importlib.util.spec_from_file_location('recard', os.path.join(REPO, 'scripts', 'recard_policies.py'))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize('card', CARDS, ids=[os.path.relpath(c, REPO) for c in CARDS])
def test_card_names_the_command_for_its_own_checkpoint(card):
    ev = json.load(open(card))['eval']
    argv = shlex.split(ev['command'])
    assert argv[0] == 'stage-eval'
    assert argv[argv.index('--policy') + 1] == os.path.relpath(card, REPO)[:-5] + '.pt'
    assert int(argv[argv.index('--episodes') + 1]) == ev['episodes']
    assert int(argv[argv.index('--seed') + 1]) == ev['seed'] and int(argv[argv.index('--batch') + 1]) == ev['batch']


@pytest.mark.slow
@pytest.mark.parametrize('pt', ['policies/simple_case/p05.pt', 'policies/office/stage_n2_s0.pt'])
def test_card_command_reproduces_the_card_exactly(pt):
    assert _recard().check(os.path.join(REPO, pt)) == ''
