"""A content-addressed cache of computed arrays (the gains' LMI solutions) in the user's cache folder.

An entry is one ``.npz`` file named by the SHA-256 of everything its computation depends on
(:func:`content_key`) and holding that key again, so a file is used only for the inputs that
made it: a renamed, foreign, truncated or corrupt file is a miss, recomputed and written over,
never trusted and never an error. Arrays are stored as they are (float64 bytes), so a hit gives
bit for bit what solving again gives. Writers write a temporary name in the same folder and
rename it (``os.replace``), so concurrent writers (sweep workers) and readers only ever see
whole files. A cache folder that cannot be written is not an error either: the value is
computed and used.

The folder is ``platformdirs.user_cache_dir("swarm")``; ``SWARM_CACHE_DIR`` replaces it.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["cache_dir", "content_key", "load_entry", "store_entry", "CACHE_ENV"]

CACHE_ENV = "SWARM_CACHE_DIR"
_KEY = "__key__"


def cache_dir() -> Path:
    """The cache folder: ``$SWARM_CACHE_DIR``, else the platform's user cache folder for swarm."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    from platformdirs import user_cache_dir  # only when caching: a few ms

    return Path(user_cache_dir("swarm"))


def _feed(h, value) -> None:
    """Hash ``value`` unambiguously: its type tag, then its exact contents."""
    if value is None:
        h.update(b"N")
    elif isinstance(value, (bool, np.bool_)):
        h.update(b"b1" if value else b"b0")
    elif isinstance(value, (int, np.integer)):
        h.update(b"i" + str(int(value)).encode() + b";")
    elif isinstance(value, (float, np.floating)):
        h.update(b"f" + float(value).hex().encode() + b";")
    elif isinstance(value, str):
        data = value.encode()
        h.update(b"s" + str(len(data)).encode() + b":" + data)
    elif isinstance(value, bytes):
        h.update(b"y" + str(len(value)).encode() + b":" + value)
    elif isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(b"a" + a.dtype.str.encode() + str(a.shape).encode() + b":" + a.tobytes())
    elif isinstance(value, (list, tuple)):
        h.update(b"l" + str(len(value)).encode() + b"[")
        for v in value:
            _feed(h, v)
        h.update(b"]")
    elif isinstance(value, dict):
        h.update(b"d" + str(len(value)).encode() + b"{")
        for k in sorted(value):
            _feed(h, str(k))
            _feed(h, value[k])
        h.update(b"}")
    else:
        raise TypeError(f"content_key: cannot hash a {type(value).__name__}")


def content_key(kind: str, parts: dict) -> str:
    """Hex SHA-256 of ``kind`` and ``parts`` (names to numbers, strings, arrays, lists, dicts, None).

    Arrays count by dtype, shape and bytes; floats by their exact value (``float.hex``)."""
    h = hashlib.sha256()
    _feed(h, kind)
    _feed(h, parts)
    return h.hexdigest()


def _path(kind: str, key: str) -> Path:
    return cache_dir() / kind / f"{key}.npz"


def load_entry(kind: str, key: str) -> tuple[dict[str, np.ndarray], dict] | None:
    """The arrays and the JSON metadata stored under ``key``, or None: no entry, or a file that is
    not a whole entry for this key (it will be written over)."""
    try:
        with np.load(_path(kind, key), allow_pickle=False) as z:
            data = {name: z[name] for name in z.files}
        if str(data.pop(_KEY)) != key:
            return None
        meta = json.loads(str(data.pop("__meta__")))
        return (data, meta) if isinstance(meta, dict) else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def store_entry(kind: str, key: str, arrays: dict[str, np.ndarray], meta: dict) -> bool:
    """Write an entry atomically (a temporary name in the folder, then ``os.replace``). Returns
    False, writing nothing, where the folder cannot be written or ``meta`` is not JSON."""
    final = _path(kind, key)
    try:
        text = json.dumps(meta, allow_nan=True)
    except (TypeError, ValueError):  # metadata JSON cannot hold exactly: not stored
        return False
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{key[:16]}.", suffix=".npz", dir=final.parent)
    except OSError:
        return False
    try:
        with os.fdopen(fd, "wb") as f:
            entries: dict[str, np.ndarray] = {_KEY: np.array(key), "__meta__": np.array(text), **arrays}
            np.savez(f, **entries)  # type: ignore[arg-type]  # numpy's stub reads **kwds as allow_pickle
        os.replace(tmp, final)
        return True
    except OSError:
        return False
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
