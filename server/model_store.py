"""Reads of the study record's `models` table: the registered versions, where each lives, what it learned from.

Writes go through `server.training_data.register_model` (on the recorder's
writer thread); this module only reads, on the runtime's read connection.
"""

from __future__ import annotations

import json
from pathlib import Path

from server.api_models import ModelView
from server.control import ActionError
from server.store import Store

_MODELS_SQL = (
    "SELECT m.version, m.parent, m.path, m.fingerprint, m.created_at, m.manifest, p.code"
    " FROM models m LEFT JOIN participants p ON p.id = m.participant_id ORDER BY m.created_at, m.version"
)


def _sessions_of(manifest_text: str | None) -> list[str]:
    try:
        sessions = json.loads(manifest_text or "{}").get("training_data", {}).get("sessions", [])
    except (json.JSONDecodeError, AttributeError):
        return []
    return [str(s) for s in sessions] if isinstance(sessions, list) else []


def model_views(
    store: Store, robots_by_version: dict[str, list[str]], default_version: str | None
) -> list[ModelView]:
    """Every registered version, oldest first, with the robots running it now."""
    out = []
    for version, parent, path, fingerprint, created_at, manifest, code in store.db.execute(
        _MODELS_SQL
    ).fetchall():
        robots = sorted(robots_by_version.get(version, []))
        default = version == default_version
        out.append(
            ModelView(
                version=version,
                parent=parent,
                path=path,
                fingerprint=fingerprint or "",
                participant=code,
                created_at=created_at,
                robots=robots,
                default=default,
                in_use=bool(robots) or default,
                sessions=_sessions_of(manifest),
            )
        )
    return out


def registered_path(store: Store, version: str) -> Path:
    """The bundle folder of a registered version; 404 naming the known ones if it is not registered."""
    found = store.db.execute("SELECT path FROM models WHERE version = ?", [version]).fetchone()
    if found is None:
        known = [
            v for (v,) in store.db.execute("SELECT version FROM models ORDER BY created_at DESC LIMIT 5")
        ]
        raise ActionError(
            404, f"no model version {version!r} is registered (newest: {', '.join(known) or 'none'})"
        )
    if not found[0]:
        raise ActionError(
            409, f"model version {version!r} is registered without a bundle folder (cannot be loaded)"
        )
    return Path(found[0])


def finished_sessions_with_frames(store: Store) -> list[int]:
    """The default training selection: every ended (or imported) session that has FACT rows."""
    rows = store.db.execute(
        "SELECT s.id FROM sessions s WHERE s.ended_at IS NOT NULL"
        " AND EXISTS (SELECT 1 FROM frames f WHERE f.session_id = s.id) ORDER BY s.id"
    ).fetchall()
    return [r[0] for r in rows]
