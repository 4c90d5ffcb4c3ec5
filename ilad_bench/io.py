"""Atomic writes and content hashes. Every result file of the suite goes through here, so a
killed process never leaves a half-written file where a finished one is expected."""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is fsynced and renamed onto `path`.
    The temporary name ends with `path`'s own extension, so writers that pick a format from the
    file name (imageio, ffmpeg, trimesh) write the right one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp_path, 0o644)  # mkstemp makes 0600; results are meant to be shared
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def file_lock(path: str | os.PathLike) -> Any:
    """The suite's one inter-process lock: an exclusive `filelock.FileLock` on `path` (its folder
    is made). `with file_lock(p):` waits for it; `.acquire(timeout=0)` fails at once with
    `filelock.Timeout` when another process holds it. Released when the holder exits, kill -9
    included (flock on Unix)."""
    from filelock import FileLock

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(path))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write `obj` as indented, key-sorted JSON to `path` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> None:
    """`torch.save` to `path` atomically."""
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def atomic_write_video(path: str | os.PathLike, frames: "list[Any]", fps: float) -> None:
    """Write RGB `frames` (H, W, 3 uint8 arrays) as a video (format from the extension) atomically."""
    import imageio.v2 as imageio

    with atomic_path(path) as tmp:
        imageio.mimwrite(str(tmp), frames, fps=fps)


def _json_default(o: Any) -> Any:
    if isinstance(o, Path):
        return str(o)
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of `data`."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def without_new_defaults(obj: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """A copy of `obj` without the keys that `defaults` lists (nested dicts key by key) while
    they hold that default: a setting added after hashes of `obj` existed leaves those hashes
    as they were until someone changes it. The one compatibility rule of the suite's hashes
    (run configs, `harness.common.NEW_DEFAULTS`; demo dataset keys, `DemoSpec.config`)."""
    out = dict(obj)
    for key, default in defaults.items():
        if isinstance(default, dict) and isinstance(out.get(key), dict):
            out[key] = without_new_defaults(out[key], default)
        elif key in out and out[key] == default:
            del out[key]
    return out


def hash_json(obj: Any) -> str:
    """Hex SHA-256 of the canonical JSON form of `obj` (sorted keys, no whitespace)."""
    return sha256_bytes(json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default).encode())


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file."""
    with open(path, encoding="utf-8") as f:
        return json.load(f)
