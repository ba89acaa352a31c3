"""heyoka's compiled code, kept in a private disk cache: every engine built on heyoka
compiles through :func:`compiled`, which points heyoka's LLVM cache at :func:`cache_dir`
(or turns it off where that directory cannot be trusted) and compiles again past a damaged
entry."""

from __future__ import annotations

import os
import stat
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")


def compiled(build: Callable[[], T]) -> T:
    """``build()``: a heyoka integrator or compiled function, its code from heyoka's disk
    cache where it is there (:func:`_use_disk_cache`).

    heyoka checks that a cache entry is the one asked for (the whole key: the code, the
    compilation flags, the environment), not that its object code is whole: a damaged entry
    fails to load. The cache is then cleared (heyoka's own calls) and the code compiled
    again, with a warning; a second failure is not the cache's and is raised.
    """
    import heyoka as hy

    _use_disk_cache()
    try:
        return build()
    except (ValueError, RuntimeError) as exc:
        if not hy.llvm_state.get_diskcache_enabled():
            raise
        line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        warnings.warn(
            f"compiled-integrator cache {hy.llvm_state.get_diskcache_path()}: an entry could "
            f"not be loaded ({line}); the cache is cleared and the code compiled again",
            stacklevel=2,
        )
        hy.llvm_state.clear_diskcache()
        hy.llvm_state.clear_memcache()
        return build()


def cache_dir() -> Path:
    """Where compiled integrators are kept: ``$TETHERLIFT_CACHE``, else
    ``$XDG_CACHE_HOME/tetherlift`` (default ``~/.cache/tetherlift``)."""
    root = os.environ.get("TETHERLIFT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "tetherlift"
    )
    return Path(root).expanduser()


def unsafe_reason(path: Path) -> str | None:
    """Why ``path`` must not be trusted (as ssh judges key files), or None if it may be.

    A cache holds native code that this process will run: it must be owned by the user and
    writable by nobody else.
    """
    try:
        st = path.lstat()
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(st.st_mode):
        return f"{path} is a symbolic link"
    if st.st_uid != os.getuid():
        return f"{path} is owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})"
    return None


_DISK_CACHE_CHECKED = False


def _use_disk_cache() -> None:
    """Point heyoka's own LLVM disk cache at a private directory, or turn it off.

    heyoka keys its cache by the LLVM code of the compiled system (the symbolic Eq. 2 and the
    length law), so an edit anywhere in the physics compiles anew and never loads a stale
    integrator. The directory is created 0700; one that another user could have written is
    refused (compiled in memory instead, with a warning).
    """
    global _DISK_CACHE_CHECKED
    if _DISK_CACHE_CHECKED:
        return
    import heyoka as hy

    _DISK_CACHE_CHECKED = True
    directory = cache_dir() / "heyoka"
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        reason = unsafe_reason(directory) or unsafe_reason(directory / "cache.db")
    except OSError as exc:
        reason = f"{directory}: {exc.strerror}"
    if reason is None:
        hy.llvm_state.set_diskcache_path(str(directory))
        hy.llvm_state.set_diskcache_enabled(True)
        return
    hy.llvm_state.set_diskcache_enabled(False)
    warnings.warn(f"compiled-integrator cache refused: {reason}; compiling in memory", stacklevel=3)
