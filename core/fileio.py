"""Atomic writes, strict JSON, hashes and safe opening: outputs appear whole under their
name or not at all, JSON written is always strict (no NaN or Infinity), inputs are only ever
regular files, and writes inside a session never follow a link out of it."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import tempfile
from pathlib import Path

from reach.core.errors import InputFormatError, ReachError


def _read_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside `path`; rename it into place only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix or ".tmp",
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes files owner-only; outputs are for the whole lab (as umask allows).
        if os.path.isfile(tmp):
            os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path, data: bytes, sync: bool = True) -> None:
    """Write `data` under `path` whole or not at all. `sync=False` skips the fsync where a
    file lost to a power cut is harmless (it can be rebuilt from what it describes)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            if sync:
                os.fsync(f.fileno())


def atomic_write_text(path, text: str, sync: bool = True) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), sync=sync)


def to_json(obj, indent: int | None = None, what: str | None = None, **kw) -> str:
    """`json.dumps` that refuses NaN and Infinity (which are not JSON) with a one-line error
    naming what was being written, instead of writing them."""
    try:
        return json.dumps(obj, indent=indent, allow_nan=False, **kw)
    except ValueError as exc:
        raise ReachError(f"{what or 'output'}: refusing to write a non-finite number as JSON ({exc})") from None


def atomic_write_json(path, obj, sync: bool = True) -> None:
    atomic_write_text(path, to_json(obj, indent=2, what=str(path)) + "\n", sync=sync)


def check_inside(path, root) -> Path:
    """`path` itself, after checking that it resolves (links followed) to a place inside
    `root`: a write inside a session never follows a link out of it."""
    path, root = Path(path), Path(root)
    real_root = root.resolve()
    real = path.resolve()
    if real != real_root and real_root not in real.parents:
        raise ReachError(f"{path}: resolves to {real}, outside {root}; refusing to write through a link")
    return path


_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


def append_line(path, line: str, root=None, sync: bool = True) -> None:
    """Append one line (a newline is added) to `path` in a single write, never through a
    symbolic link (O_NOFOLLOW where the platform has it) and, given `root`, never to a place
    outside it."""
    path = Path(path)
    if root is not None:
        check_inside(path.parent, root)
    if path.is_symlink():
        raise ReachError(f"{path}: is a symbolic link; refusing to append through it")
    data = (line.rstrip("\n") + "\n").encode("utf-8")
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | _NOFOLLOW | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        raise ReachError(f"{path}: cannot append ({exc.strerror or exc})") from None
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        if sync:
            os.fsync(fd)
    except OSError as exc:
        raise ReachError(f"{path}: cannot append ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def open_regular(path, what: str = "file"):
    """Open `path` for binary reading only if it is a regular file: a FIFO, a device
    (/dev/zero) or a folder is refused at once instead of hanging or reading forever."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    except IsADirectoryError:
        raise InputFormatError(path, None, f"is a folder, not a {what}") from None
    except OSError as exc:
        raise InputFormatError(path, None, f"cannot read ({exc.strerror or exc})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = "a folder" if stat.S_ISDIR(mode) else "a pipe" if stat.S_ISFIFO(mode) else \
            "a device" if (stat.S_ISCHR(mode) or stat.S_ISBLK(mode)) else "not a regular file"
        raise InputFormatError(path, None, f"is {kind}, not a {what}")
    if hasattr(os, "set_blocking"):
        os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def sha256_file(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def read_input_bytes(path) -> bytes:
    """An input file's bytes, or an InputFormatError naming the file and why it cannot be read."""
    with open_regular(path) as f:
        try:
            return f.read()
        except OSError as exc:
            raise InputFormatError(Path(path), None, f"cannot read file ({exc.strerror or exc})") from None


class _NonFinite(ValueError):
    pass


def _refuse_constant(name):
    raise _NonFinite(name)


def parse_json_strict(text: str):
    """json.loads that refuses NaN, Infinity and -Infinity (Python accepts them by default)."""
    return json.loads(text, parse_constant=_refuse_constant)


def read_json_object(path, missing: str = "no such file") -> dict:
    """A JSON object from `path`, or an InputFormatError naming the file (and the line, for
    invalid JSON). `missing` is the message for a file that is not there."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise InputFormatError(path, None, missing)
    with open_regular(path, "JSON file") as f:
        raw = f.read()
    try:
        data = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise InputFormatError(path, f"line {exc.lineno}", f"not valid JSON: {exc.msg}") from None
    except UnicodeDecodeError:
        raise InputFormatError(path, None, "not a UTF-8 text file") from None
    except _NonFinite as exc:
        raise InputFormatError(path, None, f"holds {exc.args[0]}, which is not a JSON number") from None
    if not isinstance(data, dict):
        raise InputFormatError(path, None, "expected a JSON object")
    return data
