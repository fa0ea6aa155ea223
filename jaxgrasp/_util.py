"""Small shared helpers (floor 0: imports nothing of jaxgrasp)."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
from collections.abc import Iterator
from typing import IO, Any

__all__ = ["atomic_open", "static_field"]


def static_field(default: Any = dataclasses.MISSING) -> Any:
    """A dataclass field that `jax.tree_util.register_dataclass` treats as static."""
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=dict(static=True))
    return dataclasses.field(default=default, metadata=dict(static=True))


@contextlib.contextmanager
def atomic_open(path: str, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside `path`; on success it replaces `path` atomically.

    A crash or an exception inside the block leaves `path` untouched (no half-written
    files for concurrent readers or resumed runs).
    """
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
