"""Output files: the rules for where they may go, and atomic writes (a temporary name in the
same folder, renamed only on success), so nothing half-written is left under a final name."""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import UsageError

__all__ = ["atomic_path", "write_json", "write_npz", "output_dir", "output_file", "to_plain"]


@contextmanager
def atomic_path(final: str | os.PathLike, suffix: str = ""):
    """Yield a temporary path next to ``final``; rename it to ``final`` only on success."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.stem}.", suffix=suffix or final.suffix, dir=final.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; the final file gets the usual mode
        os.replace(tmp, final)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def to_plain(obj):
    """``obj`` as JSON can hold it: numpy scalars and arrays as numbers and lists, dict keys as
    strings, non-finite floats as their names ("inf", "nan")."""
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else str(v)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(to_plain(data), indent=2) + "\n")


NPZ_LEVEL = 1  # zlib level of a large .npz: a 1,000-drone log compresses 2.4x faster than at numpy's 6, 4 % larger
COMPRESS_ABOVE = 64e6  # bytes of arrays above which an .npz is compressed (a 1,000-drone log: to 2/5)


def write_npz(path, **arrays) -> None:
    """``arrays`` into an ``.npz`` (read by ``np.load``): compressed at zlib level ``NPZ_LEVEL``
    when they hold more than ``COMPRESS_ABOVE`` bytes, else stored. A log of floats compresses
    little when it is small (swarm70's 25 MB to 20 MB, in 0.6 s of a 3 s run) and well when it
    is a large, regular formation's; numpy's own writers have no level to set."""
    values = {name: np.asanyarray(v) for name, v in arrays.items()}
    deflate = sum(v.nbytes for v in values.values()) > COMPRESS_ABOVE
    method = zipfile.ZIP_DEFLATED if deflate else zipfile.ZIP_STORED
    with atomic_path(path, suffix=".npz") as tmp:
        with zipfile.ZipFile(tmp, "w", compression=method, compresslevel=NPZ_LEVEL if deflate else None) as zf:
            for name, value in values.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, value, allow_pickle=False)


def output_dir(directory: str | os.PathLike, create: bool = True) -> Path:
    """``directory``, created if needed (``create``); refused when it names an existing file (or
    lies under one). ``create=False`` checks the path before a run, which creates it when it saves."""
    out = Path(directory)
    if str(directory) == "":
        raise UsageError("output folder '': give a folder name")
    for p in (out, *out.parents):
        if p.exists() and not p.is_dir():
            raise UsageError(f"{out}: {p} is a file, not a folder")
    if create:
        out.mkdir(parents=True, exist_ok=True)
    return out


def output_file(path: str | os.PathLike, what: str = "output file") -> Path:
    """``path`` for a file to be written: refused when it is an existing folder or lies under a file."""
    out = Path(path)
    if str(path) == "":
        raise UsageError(f"{what} '': give a file name")
    if out.is_dir():
        raise UsageError(f"{out}: is a folder; give a file name for the {what}")
    for p in out.parents:
        if p.exists() and not p.is_dir():
            raise UsageError(f"{out}: {p} is a file, not a folder")
    return out
