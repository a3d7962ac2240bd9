"""Where a command writes: every output path checked before anything is computed, so a
mistake is one line naming the path and the fix, never a traceback after an hour's work."""

from __future__ import annotations

from pathlib import Path

from sphbench.errors import RunFileError


def output_dir(path: Path, option: str) -> Path:
    """``path`` as a directory to write into, created if needed."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunFileError(f"{option} {path}: is a file; give a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunFileError(f"{option} {path}: cannot create the directory "
                           f"({exc.strerror}); give a directory you can write") from None
    return path


def output_file(path: Path, option: str, overwrite: bool = True) -> Path:
    """``path`` as a file to write: its directory must exist, and it must not be one."""
    path = Path(path)
    if path.is_dir():
        raise RunFileError(f"{option} {path}: is a directory; give a file name")
    if not path.parent.is_dir():
        raise RunFileError(f"{option} {path}: no directory {path.parent}; create it first")
    if not overwrite and path.exists():
        raise RunFileError(f"{option} {path}: exists; choose another name")
    return path
