"""Atomic result files: written to a temporary sibling, then renamed into place, so an
interrupted run never leaves a half-written file and never destroys an earlier one.

This is the project's one atomic writer; everything that writes results goes through it.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def _atomic(path, write, suffix: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; these are ordinary result files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def json_bytes(data) -> bytes:
    """``data`` as indented JSON; NumPy arrays and scalars and paths become plain values."""
    return json.dumps(data, indent=2, default=_jsonable).encode()


def atomic_write_json(path, data: dict) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically."""
    text = json_bytes(data)
    return _atomic(path, lambda f: f.write(text), ".json")


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return _atomic(path, lambda f: f.write(data), ".tmp")


def atomic_savefig(path, fig, **savefig_kwargs) -> Path:
    """A matplotlib figure rendered to bytes (PNG unless ``format=`` says otherwise), then
    written to ``path`` atomically. The caller closes the figure."""
    from io import BytesIO

    buf = BytesIO()
    fig.savefig(buf, **{"format": "png", **savefig_kwargs})
    return atomic_write_bytes(path, buf.getvalue())


def atomic_save_npz(path, **arrays) -> Path:
    """``np.savez_compressed`` to ``path`` atomically."""
    return _atomic(path, lambda f: np.savez_compressed(f, **arrays), ".npz")


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
