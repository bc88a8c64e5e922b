"""The study database (token hashes, participant data) and its -wal/-shm are 0600, new or existing."""

from __future__ import annotations

import os
import stat

from server.private_files import make_private
from server.store import open_store


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_new_database_and_its_wal_and_shm_are_0600_whatever_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        store = open_store(tmp_path / "study.db")
        with store.conn:
            store.db.execute("CREATE TABLE t (x)")
            store.db.execute("INSERT INTO t VALUES (1)")
        side = [tmp_path / f"study.db{s}" for s in ("-wal", "-shm")]
        assert all(p.exists() for p in side)
        assert [mode(tmp_path / "study.db"), *map(mode, side)] == [0o600, 0o600, 0o600]
        store.close()
    finally:
        os.umask(old)


def test_an_existing_world_readable_database_is_tightened_when_opened(tmp_path):
    open_store(tmp_path / "old.db").close()
    for name in ("old.db", "old.db-wal", "old.db-shm"):
        if (tmp_path / name).exists():
            os.chmod(tmp_path / name, 0o644)
    store = open_store(tmp_path / "old.db")
    assert mode(tmp_path / "old.db") == 0o600
    assert all(mode(p) == 0o600 for p in tmp_path.glob("old.db-*"))
    store.close()


def test_make_private_keeps_owner_bits_and_leaves_directories_alone(tmp_path):
    script = tmp_path / "run.sh"
    script.write_text("")
    os.chmod(script, 0o755)
    make_private(script)
    assert mode(script) == 0o700
    folder = tmp_path / "dir"
    folder.mkdir(mode=0o755)
    make_private(folder)
    assert mode(folder) == 0o755
