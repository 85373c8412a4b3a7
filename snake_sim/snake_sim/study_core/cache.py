"""A result cache on disk: one JSON file per key under a root folder (default ``out/cache``).

Keys are hashes of everything a result depends on, salted with
:func:`code_fingerprint` (a hash of the dynamics core's and the serpenoid's
source), so editing the physics invalidates old entries by itself instead of
serving stale numbers. Writes are atomic (temporary file, then rename), so
parallel workers sharing the folder never see half a file.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import pathlib
import tempfile

DEFAULT_CACHE_DIR = pathlib.Path('out') / 'cache'


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hex SHA-256 over the source files the rollout figures depend on."""
    import snake_gait.core
    import snake_sim.core
    import snake_sim.study_core
    digest = hashlib.sha256()
    sources = sorted(pathlib.Path(snake_sim.core.__file__).parent.glob('*.py'))
    sources.append(pathlib.Path(snake_gait.core.__file__).parent / 'serpenoid.py')
    for path in sources:
        digest.update(path.name.encode() + path.read_bytes())
    rollouts = pathlib.Path(snake_sim.study_core.__file__).parent / 'rollouts.py'
    digest.update(rollouts.read_bytes())
    return digest.hexdigest()


class ResultCache:
    """JSON values stored by hex key under ``root/<namespace>/<key[:2]>/<key>.json``."""

    def __init__(self, root: str | os.PathLike = DEFAULT_CACHE_DIR, namespace: str = 'rollouts'):
        self.root = pathlib.Path(root)
        self.folder = self.root / namespace
        self.hits = 0
        self.misses = 0

    def _path(self, key: str) -> pathlib.Path:
        return self.folder / key[:2] / f'{key}.json'

    def get(self, key: str):
        """The stored value, or None."""
        try:
            value = json.loads(self._path(key).read_text())
        except (OSError, ValueError):
            self.misses += 1
            return None
        self.hits += 1
        return value

    def put(self, key: str, value) -> None:
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=path.parent, suffix='.tmp')
        with os.fdopen(handle, 'w') as stream:
            json.dump(value, stream)
        os.replace(temporary, path)


class NullCache:
    """The cache interface that stores nothing (``--no-cache``)."""
    hits = misses = 0

    def get(self, key: str):
        return None

    def put(self, key: str, value) -> None:
        pass
