"""Policy checkpoints: ``FILE.pt`` (actor state_dict + small metadata) and the model card ``FILE.json``.

``FILE.pt`` is ``torch.save({'format': 'stage_policy', 'format_version': 1, 'state_dict': ...,
'meta': {...}})`` with only tensors / str / int / float / bool / dict / list inside, so it loads with
``torch.load(path, weights_only=True)`` (no pickled code). The model card (JSON beside it) holds
the map name + content hash, the architecture (``ActorConfig``), OBS_VERSION, the training config,
seed, git commit, wall time, machine (nproc, CPU model) and the evaluation result.

:func:`load_policy` refuses, with a :class:`CheckpointError` whose ``str`` is one line naming the
file, the problem and what to do: missing file, not a PyTorch file, a truncated one, one that
pickles Python objects (not weights-only), a torch file of another kind, missing or corrupt model
card, a checkpoint for another map (content-hash mismatch) or another observation version, a
state_dict that does not fit the architecture.
"""
from __future__ import annotations

import json
import os
import re
import zipfile
from typing import Optional

import torch

from stage_planner.learning.actor import Actor, ActorConfig
from stage_planner.learning.learned_policy import LearnedPolicy
from stage_planner.core.machine import git_commit, machine_info
from stage_planner.core.observation import OBS_VERSION, MapStatic

FORMAT = 'stage_policy'
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint cannot be used; ``str`` is one line naming the file and what is wrong."""


def file_sha256(path: str) -> str:
    """SHA-256 of a file's bytes (names the exact checkpoint a derived result was made from)."""
    import hashlib
    with open(path, 'rb') as f:
        return hashlib.sha256(f.read()).hexdigest()


def card_path(pt_path: str) -> str:
    return pt_path[:-3] + '.json' if pt_path.endswith('.pt') else pt_path + '.json'




# the keys save_policy writes itself (the rest of a card is its caller's ``extra``)
CARD_KEYS = ('format', 'format_version', 'checkpoint', 'map', 'obs_version', 'architecture', 'train_config', 'seed',
             'git_commit', 'wall_time_s', 'machine', 'eval', 'curve')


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
        'git_commit': git_commit(),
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


_ZIP_MAGIC = b'PK\x03\x04'
# torch.save(..., _use_new_zipfile_serialization=False) starts with its pickled magic number
_LEGACY_MAGIC = b'\x80\x02\x8a\nl\xfc\x9cF\xf9 j\xa8P\x19.'
_RETRAIN = 'copy it again or re-run stage-train'


def read_blob(path: str):
    """``torch.load(path, weights_only=True)``, or a CheckpointError saying in one line what the
    file is instead (torch's own message is a paragraph about the weights_only default)."""
    if not os.path.isfile(path):
        raise CheckpointError(f'{path}: checkpoint file not found')
    size = os.path.getsize(path)
    with open(path, 'rb') as f:
        head = f.read(len(_LEGACY_MAGIC))
    if size == 0:
        raise CheckpointError(f'{path}: empty file (0 bytes), an interrupted save or copy: {_RETRAIN}')
    if head.startswith(_ZIP_MAGIC):
        if not zipfile.is_zipfile(path):
            raise CheckpointError(f'{path}: truncated checkpoint ({size} bytes, the zip archive has no end): {_RETRAIN}')
        with zipfile.ZipFile(path) as z:
            if not any(n.endswith('/data.pkl') for n in z.namelist()):
                raise CheckpointError(f'{path}: a zip archive but not a PyTorch checkpoint (no data.pkl): '
                                      'pass a .pt written by stage-train')
    elif not head.startswith(_LEGACY_MAGIC):
        raise CheckpointError(f'{path}: not a PyTorch checkpoint (neither a torch zip archive nor a torch pickle): '
                              'pass a .pt written by stage-train')
    try:
        return torch.load(path, map_location='cpu', weights_only=True)
    except EOFError:
        raise CheckpointError(f'{path}: truncated checkpoint ({size} bytes, ends inside its data): {_RETRAIN}') from None
    except Exception as e:   # torch raises RuntimeError / UnpicklingError / KeyError ... with long texts
        text = str(e)
        glob = re.search(r'Unsupported global: GLOBAL (\S+)', text)
        if glob:
            raise CheckpointError(f'{path}: not a weights-only checkpoint (it pickles the Python object '
                                  f'{glob.group(1)}, and loading that could run code): pass a .pt written by '
                                  'stage-train, which holds only tensors and plain data') from None
        if 'Weights only load failed' in text:
            raise CheckpointError(f'{path}: not a weights-only checkpoint (its pickle uses operations a '
                                  'weights-only load refuses): pass a .pt written by stage-train') from None
        if 'unexpected EOF' in text:   # the legacy (pickle) format cut short
            raise CheckpointError(f'{path}: truncated checkpoint ({size} bytes, ends inside its data): '
                                  f'{_RETRAIN}') from None
        first = next((ln.strip() for ln in text.splitlines() if ln.strip()), type(e).__name__)
        raise CheckpointError(f'{path}: damaged checkpoint ({first[:100]}): {_RETRAIN}') from None


def map_difference(card_map: dict, topo) -> str:
    """What differs between the map a checkpoint's card records and ``topo``, in a short phrase."""
    diffs = []
    if card_map.get('name') != topo.name:
        diffs.append(f'map {card_map.get("name")!r} vs {topo.name!r}')
    if card_map.get('num_robots') not in (None, len(topo.scenario.robots)):
        diffs.append(f'{card_map["num_robots"]} robots vs {len(topo.scenario.robots)}')
    prior = {f'{a}-{b}': p for (a, b), p in sorted(topo.vulnerable.items())}
    theirs = card_map.get('vulnerable_prior')
    if isinstance(theirs, dict) and theirs != prior:
        d = [f'{k}: {theirs.get(k, "none")} vs {prior.get(k, "none")}' for k in sorted(set(theirs) | set(prior))
             if theirs.get(k) != prior.get(k)]
        diffs.append('edge priors ' + ', '.join(d[:3]) + (f' (+{len(d) - 3} more)' if len(d) > 3 else ''))
    return ', '.join(diffs) or 'the map content or its horizon differs'


def load_checkpoint(path: str, topo) -> tuple:
    """Validate ``path`` against ``topo``; returns ``(actor, card)``. Raises CheckpointError."""
    blob = read_blob(path)
    if not isinstance(blob, dict) or blob.get('format') != FORMAT or not isinstance(blob.get('state_dict'), dict):
        raise CheckpointError(f'{path}: a PyTorch file but not a STAGE policy checkpoint (expected a dict with '
                              f'format {FORMAT!r}): pass a .pt written by stage-train')
    card = read_card(path)
    want = topo.content_hash()
    mp = card['map'] if isinstance(card['map'], dict) else {}
    got = mp.get('content_hash')
    meta = blob.get('meta', {})
    if got != want or meta.get('map_hash') != want:
        raise CheckpointError(f'{path}: trained for map {mp.get("name")!r} (hash {str(got)[:12]}), not for '
                              f'{topo.name!r} (hash {want[:12]}): {map_difference(mp, topo)}; give the map and '
                              'overrides it was trained with (its model card records them) or train one for this map')
    if card['obs_version'] != OBS_VERSION or meta.get('obs_version') != OBS_VERSION:
        raise CheckpointError(f'{path}: observation version {card["obs_version"]} but this code builds '
                              f'version {OBS_VERSION}: re-train it with this code (stage-train)')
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
