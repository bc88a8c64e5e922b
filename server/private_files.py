"""Files only the server's user may read: the study database (with its -wal/-shm) holds token hashes and
participant data, so it is created 0600 and an existing one is tightened to 0600 when opened.

SQLite creates the -wal and -shm files with the database file's permissions, so making the main
file private before the first connection covers all three (tests/server/test_private_files.py).
"""

from __future__ import annotations

import logging
import os
import stat
from pathlib import Path

log = logging.getLogger(__name__)
PRIVATE_MODE = 0o600
SQLITE_SIDE_FILES = ("-wal", "-shm", "-journal")


def make_private(path: str | Path) -> None:
    """Create `path` empty with mode 0600 if it does not exist; take group/other access off if it does."""
    path = Path(path)
    try:
        os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, PRIVATE_MODE))
        return
    except FileExistsError:
        if not path.is_file():
            return  # a directory or device is not ours to change (the caller reports what it is)
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        try:
            os.chmod(path, mode & ~0o077)
        except PermissionError:  # not ours: say so, do not stop the study
            log.warning("%s is readable by others (mode %o) and not ours to change", path, mode)


def make_database_private(path: str | Path) -> None:
    """The database file and whichever of its SQLite side files exist."""
    make_private(path)
    for suffix in SQLITE_SIDE_FILES:
        side = Path(f"{path}{suffix}")
        if side.exists():
            make_private(side)
