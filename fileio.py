"""Atomic writes and hashes: outputs appear whole under their name, or not at all."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path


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


def atomic_write_json(path, obj, sync: bool = True) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n", sync=sync)


def sha256_file(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def read_input_bytes(path) -> bytes:
    """An input file's bytes, or an InputFormatError naming the file and why it cannot be read."""
    from .errors import InputFormatError

    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise InputFormatError(Path(path), None, f"cannot read file ({exc.strerror or exc})") from None


def read_json_object(path, missing: str = "no such file") -> dict:
    """A JSON object from `path`, or an InputFormatError naming the file (and the line, for
    invalid JSON). `missing` is the message for a file that is not there."""
    from .errors import InputFormatError

    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputFormatError(path, None, missing) from None
    except OSError as exc:
        raise InputFormatError(path, None, f"cannot read ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise InputFormatError(path, f"line {exc.lineno}", f"not valid JSON: {exc.msg}") from None
    except UnicodeDecodeError:
        raise InputFormatError(path, None, "not a text file") from None
    if not isinstance(data, dict):
        raise InputFormatError(path, None, "expected a JSON object")
    return data
