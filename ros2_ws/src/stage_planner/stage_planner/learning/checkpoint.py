"""Policy checkpoints: ``FILE.pt`` (actor state_dict + small metadata) and the model card ``FILE.json``.

``FILE.pt`` is ``torch.save({'format': 'stage_policy', 'format_version': 1, 'state_dict': ...,
'meta': {...}})`` with only tensors / str / int / float / bool / dict / list inside, so it loads with
``torch.load(path, weights_only=True)`` (no pickled code). The model card (JSON beside it) holds
the map name + content hash, the architecture (``ActorConfig``), OBS_VERSION, the training config,
seed, git commit, wall time, machine (nproc, CPU model) and the evaluation result.

:func:`load_policy` refuses, with a :class:`CheckpointError` whose ``str`` is one line naming the
file and the problem: missing file, unreadable / non-torch / wrong-format file, missing or corrupt
model card, a checkpoint for another map (content-hash mismatch) or another observation version,
a state_dict that does not fit the architecture.
"""
from __future__ import annotations

import json
import os
import subprocess
from typing import Optional

import torch

from stage_planner.learning.actor import Actor, ActorConfig
from stage_planner.learning.learned_policy import LearnedPolicy
from stage_planner.core.machine import machine_info
from stage_planner.core.observation import OBS_VERSION, MapStatic

FORMAT = 'stage_policy'
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint cannot be used; ``str`` is one line naming the file and what is wrong."""


def card_path(pt_path: str) -> str:
    return pt_path[:-3] + '.json' if pt_path.endswith('.pt') else pt_path + '.json'


def _git_commit() -> str:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=here, capture_output=True, text=True,
                              timeout=5).stdout.strip() or 'unknown'
    except Exception:
        return 'unknown'




def save_policy(path: str, actor: Actor, topo, train_config=None, structure_blind: bool = False,
                wall_time_s: Optional[float] = None, eval_result: Optional[dict] = None,
                curve: Optional[list] = None, extra: Optional[dict] = None) -> dict:
    """Write ``path`` (.pt) and its model card; returns the card dict."""
    arch = actor.cfg.to_dict()
    meta = {'map_name': topo.name, 'map_hash': topo.content_hash(), 'obs_version': OBS_VERSION,
            'structure_blind': bool(structure_blind)}
    torch.save({'format': FORMAT, 'format_version': FORMAT_VERSION, 'meta': meta,
                'state_dict': {k: v.detach().cpu().clone() for k, v in actor.state_dict().items()}}, path)
    tc = train_config.to_dict() if hasattr(train_config, 'to_dict') else train_config
    card = {
        'format': FORMAT, 'format_version': FORMAT_VERSION,
        'checkpoint': os.path.basename(path),
        'map': {'name': topo.name, 'content_hash': topo.content_hash(),
                'num_nodes': topo.num_nodes, 'num_robots': len(topo.scenario.robots),
                'vulnerable_prior': {f'{a}-{b}': p for (a, b), p in sorted(topo.vulnerable.items())}},
        'obs_version': OBS_VERSION,
        'architecture': {'actor': arch, 'structure_blind': bool(structure_blind)},
        'train_config': tc,
        'seed': tc.get('seed') if isinstance(tc, dict) else None,
        'git_commit': _git_commit(),
        'wall_time_s': wall_time_s,
        'machine': machine_info(),
        'eval': eval_result,
        'curve': curve,
    }
    if extra:
        card.update(extra)
    with open(card_path(path), 'w') as f:
        json.dump(card, f, indent=1, default=float)
    return card


def read_card(path: str) -> dict:
    cp = card_path(path)
    if not os.path.isfile(cp):
        raise CheckpointError(f'{path}: model card {os.path.basename(cp)} is missing')
    try:
        with open(cp) as f:
            card = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f'{cp}: model card is not valid JSON ({str(e).splitlines()[0]})') from None
    if not isinstance(card, dict) or card.get('format') != FORMAT:
        raise CheckpointError(f'{cp}: not a STAGE model card (format must be {FORMAT!r})')
    for key in ('map', 'obs_version', 'architecture'):
        if key not in card:
            raise CheckpointError(f'{cp}: model card has no {key!r} entry')
    return card


def load_checkpoint(path: str, topo) -> tuple:
    """Validate ``path`` against ``topo``; returns ``(actor, card)``. Raises CheckpointError."""
    if not os.path.isfile(path):
        raise CheckpointError(f'{path}: checkpoint file not found')
    try:
        blob = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f'{path}: not a readable torch checkpoint ({msg[:120]})') from None
    if not isinstance(blob, dict) or blob.get('format') != FORMAT or not isinstance(blob.get('state_dict'), dict):
        raise CheckpointError(f'{path}: not a STAGE policy checkpoint (expected a dict with format {FORMAT!r})')
    card = read_card(path)
    want = topo.content_hash()
    mp = card['map'] if isinstance(card['map'], dict) else {}
    got = mp.get('content_hash')
    meta = blob.get('meta', {})
    if got != want or meta.get('map_hash') != want:
        raise CheckpointError(f'{path}: trained for map {mp.get("name")!r} (hash {str(got)[:12]}), not for '
                              f'{topo.name!r} (hash {want[:12]}) — map or scenario overrides differ')
    if card['obs_version'] != OBS_VERSION or meta.get('obs_version') != OBS_VERSION:
        raise CheckpointError(f'{path}: observation version {card["obs_version"]} but this code builds '
                              f'version {OBS_VERSION}')
    try:
        acfg = ActorConfig.from_dict(card['architecture']['actor'])
        actor = Actor(acfg)
    except Exception as e:
        raise CheckpointError(f'{path}: model card architecture is invalid ({type(e).__name__}: '
                              f'{str(e).splitlines()[0] if str(e) else ""})') from None
    static = MapStatic.from_topo(topo)
    if acfg.num_robots != static.N:
        raise CheckpointError(f'{path}: architecture is for {acfg.num_robots} robots, map has {static.N}')
    try:
        actor.load_state_dict(blob['state_dict'], strict=True)
    except RuntimeError as e:
        first = str(e).replace('\n', ' ').replace('\t', ' ')
        raise CheckpointError(f'{path}: state_dict does not fit the architecture in the model card '
                              f'({first[:160]})') from None
    actor.eval()
    return actor, card


def load_policy(path: str, topo) -> LearnedPolicy:
    """Load a trained policy for ``topo`` (``policy.Policy``). Raises :class:`CheckpointError`."""
    actor, card = load_checkpoint(path, topo)
    blind = bool(card['architecture'].get('structure_blind', False))
    name = os.path.basename(path)[:-3] if path.endswith('.pt') else os.path.basename(path)
    return LearnedPolicy(actor, MapStatic.from_topo(topo), structure_blind=blind, name=f'stage:{name}')
