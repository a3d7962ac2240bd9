"""Where a command writes: every output path checked before anything is computed, so a
mistake is one line naming the path and the fix, never a traceback after an hour's work."""

from __future__ import annotations

import os
from pathlib import Path

from sphbench.ground.errors import RunFileError

# the longest file name (bytes) a file system here takes: a longer one is one line, not an
# OSError from the first stat; the run file's .log sibling must fit too
NAME_MAX = 255


def _check_names(path: Path, option: str) -> None:
    for part in path.parts:
        if len(os.fsencode(part)) > NAME_MAX - 4:
            raise RunFileError(f"{option} {str(path)[:60]}...: a name of {len(os.fsencode(part))} "
                               f"bytes; file names here hold at most {NAME_MAX - 4}")


def output_dir(path: Path, option: str) -> Path:
    """``path`` as a directory to write into, created if needed."""
    path = Path(path)
    _check_names(path, option)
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
    _check_names(path, option)
    if path.is_dir():
        raise RunFileError(f"{option} {path}: is a directory; give a file name")
    if not path.parent.is_dir():
        raise RunFileError(f"{option} {path}: no directory {path.parent}; create it first")
    if not overwrite and path.exists():
        raise RunFileError(f"{option} {path}: exists; choose another name")
    return path
