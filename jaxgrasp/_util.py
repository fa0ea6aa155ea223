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


def _umask() -> int:
    """The process umask, read without changing it where Linux reports it (setting and
    restoring it would race with other threads creating files)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path: str, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside `path`; on success it replaces `path` atomically.

    A crash or an exception inside the block leaves `path` untouched (no half-written
    files for concurrent readers or resumed runs). The file gets the permissions of a
    plain ``open(path, "w")`` (0666 less the umask), not the temporary file's 0600.
    """
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


_MJX_NOISE = ("Failed to import warp:", "Failed to import mujoco_warp:")


def import_mjx() -> Any:
    """``mujoco.mjx``, imported without the two "Failed to import warp" lines.

    mujoco's ``mjx`` package prints them (with ``print``, to stdout) whenever the optional
    NVIDIA Warp backend is not installed. jaxgrasp never uses that backend, and the lines
    read like an error in a user's terminal or notebook. Anything else the import prints
    is passed through.
    """
    import io
    import sys

    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        from mujoco import mjx
    for line in buf.getvalue().splitlines(keepends=True):
        if not line.startswith(_MJX_NOISE):
            sys.stdout.write(line)
    return mjx
