"""Crash-safe persistence for tuning runs: atomic JSON checkpoints and an episode journal.

* :func:`write_json_atomic` writes to a temporary file in the same directory, fsyncs it and
  ``os.replace``-s it over the target, so a reader (or a resumed run) sees either the old or the
  new checkpoint, never a torn one.
* :class:`EpisodeJournal` appends one JSON line per finished episode (key -> J) and fsyncs after
  each batch of results; a run killed mid-iteration loses no finished episode. A torn last line
  (killed while writing) is ignored on load.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any


class CheckpointError(ValueError):
    """A checkpoint is unreadable or belongs to a different run; the message names the file."""


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` atomically (temp file + fsync + os.replace)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{target.name}.', suffix='.tmp', dir=target.parent)
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as fh:
            json.dump(data, fh, indent=1, allow_nan=False)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:  # make the rename durable
        dir_fd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass


def read_json(path: str | Path) -> Any:
    """Read a JSON file, raising :class:`CheckpointError` naming the file when it is invalid."""
    try:
        with Path(path).open(encoding='utf-8') as fh:
            return json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        msg = f'{path}: cannot read checkpoint ({exc})'
        raise CheckpointError(msg) from None


class EpisodeJournal:
    """Append-only JSON-lines log of finished episodes: ``{"key": ..., "j": ...}`` per line."""

    def __init__(self, path: str | Path) -> None:
        """Open (create) the journal at ``path``."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def load(self) -> dict[str, float]:
        """All recorded episodes (key -> J); a torn trailing line is skipped."""
        out: dict[str, float] = {}
        if not self.path.exists():
            return out
        with self.path.open(encoding='utf-8') as fh:
            for line in fh:
                try:
                    rec = json.loads(line)
                    out[str(rec['key'])] = float(rec['j'])
                except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                    continue
        return out

    def append(self, results: list[tuple[str, float]]) -> None:
        """Record finished episodes durably (flush + fsync)."""
        if not results:
            return
        torn = False
        if self.path.exists() and self.path.stat().st_size > 0:
            with self.path.open('rb') as fh:
                fh.seek(-1, os.SEEK_END)
                torn = fh.read(1) != b'\n'
        with self.path.open('a', encoding='utf-8') as fh:
            if torn:  # killed mid-line: terminate the torn record so the next one parses
                fh.write('\n')
            for key, j in results:
                fh.write(json.dumps({'key': key, 'j': j}) + '\n')
            fh.flush()
            os.fsync(fh.fileno())


def code_fingerprint() -> str:
    """sha256 (12 hex) of the simulator, controller and runner sources that J depends on.

    Stored in the checkpoint, summary and params-file header: a tuned eta is stale once the
    fingerprint of the current tree differs.
    """
    digest = hashlib.sha256()
    for package in ('balancebot_sim', 'balancebot_control'):
        root = Path(importlib.import_module(package).__file__).resolve().parent
        for path in sorted(root.glob('*.py')):
            if path.name.endswith('_node.py') or path.name == 'ros_conversions.py':
                continue  # ROS adapters do not change J
            digest.update(f'{package}/{path.name}'.encode())
            digest.update(path.read_bytes())
    here = Path(__file__).resolve().parent  # the runners and objective.py live beside us
    for name in ('episode.py', 'batch_episode.py', 'objective.py'):
        digest.update(name.encode())
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:12]


def require_same_code(ckpt: dict[str, Any], path: Path, fingerprint: str, hint: str) -> None:
    """Refuse to resume a checkpoint computed by other simulator/controller code.

    Its journaled J values would silently mix with new ones; ``hint`` says how to start over.
    """
    old = ckpt.get('code_fingerprint')
    if old != fingerprint:
        msg = (f'{path}: the simulator/controller sources changed since this checkpoint '
               f'(code fingerprint {old} -> {fingerprint}); its finished episodes are not valid '
               f'for the current code: {hint}')
        raise CheckpointError(msg)
