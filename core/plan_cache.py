"""The plan cache: plan files by the hash of what they were planned from, so an unchanged recipe's
second `drapecell plan` or `drapecell run` starts at once instead of planning for minutes.

Entries are plan files (core/plan_file.py) named ``<key>.drapecell``, where the key is
core/plan_hash.py's hash over the recipe, mould, robot, tools and drapecell itself; an entry is
used only when its manifest's hashes match again and every arm stands where it starts. The cache
lives in ``$DRAPECELL_PLAN_CACHE``, else ``$XDG_CACHE_HOME/drapecell/plans``, else
``~/.cache/drapecell/plans``; it keeps the ``MAX_ENTRIES`` most recently used plans.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

MAX_ENTRIES = 16
SUFFIX = ".drapecell"


def cache_dir() -> Path:
    if os.environ.get("DRAPECELL_PLAN_CACHE"):
        return Path(os.environ["DRAPECELL_PLAN_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "drapecell" / "plans"


def entry(key: str) -> Path:
    return cache_dir() / f"{key}{SUFFIX}"


def lookup(key: str) -> Path | None:
    """The cached plan file for ``key`` (marked as just used), or None."""
    path = entry(key)
    if not path.is_file():
        return None
    try:
        os.utime(path)
    except OSError:
        pass
    return path


def store(key: str, plan_file: Path) -> Path | None:
    """Copy ``plan_file`` into the cache under ``key`` (atomically) and drop the least recently
    used entries beyond MAX_ENTRIES. A cache that cannot be written is skipped (None): it only
    saves time."""
    target = entry(key)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(plan_file, tmp)
        os.replace(tmp, target)
    except OSError:
        return None
    finally:
        tmp.unlink(missing_ok=True)
    entries = sorted(cache_dir().glob(f"*{SUFFIX}"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in entries[MAX_ENTRIES:]:
        old.unlink(missing_ok=True)
    return target
