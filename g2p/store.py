"""Storage: every file the suite writes goes through :func:`atomic_write`, so a
process killed while writing leaves the old file or the new one, never a partial one; and
every stage's inputs are identified by :func:`config_hash`."""
from __future__ import annotations

import hashlib
import json
import os
import threading
import subprocess
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any, Callable

TMP_MARK = ".tmp"  # temp names: ".{name}.{pid}.tmp{suffix}"


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> None:
    """``write(tmp)`` then rename onto ``path``. The temp name keeps the suffix (np.savez
    appends ``.npz`` to a name without it), starts with a dot and names the process and thread
    (two threads may write one path); see :func:`stale_temps`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{threading.get_ident()}{TMP_MARK}{path.suffix}")
    write(tmp)
    tmp.replace(path)


def stale_temps(folder: Path) -> list[Path]:
    """Temp files a killed :func:`atomic_write` left in ``folder``."""
    return list(Path(folder).glob(f".*{TMP_MARK}*"))


def config_hash(config: Any) -> str:
    """16 hex digits identifying a (dataclass or JSON-able) configuration."""
    data = asdict(config) if is_dataclass(config) else config
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def claim_folder(folder: Path, name: str, key: str, config: Any) -> None:
    """Mark ``folder`` as holding the results of one configuration (``{name}`` file with its
    hash), or refuse when it already holds another's: results of two configurations never mix,
    and a resumed job never continues someone else's checkpoints."""
    path = Path(folder) / name
    if path.exists():
        old = json.loads(path.read_text())["config_hash"]
        if old != key:
            raise ValueError(f"{folder} holds results of another configuration (config hash {old} != {key}); "
                             f"write to a new out folder or delete it")
        return
    body = {"config_hash": key, "config": asdict(config) if is_dataclass(config) else config}
    atomic_write(path, lambda p: p.write_text(json.dumps(body, indent=1, default=str)))


def git_commit(root: str | Path = Path(__file__).resolve().parent.parent) -> str:
    """The checkout's short commit, ``-dirty`` when it has uncommitted changes (``unknown`` outside git)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                               text=True).stdout.strip()
        return rev.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
