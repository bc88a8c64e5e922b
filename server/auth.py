"""Role tokens: generated on first start, stored as SHA-256 hashes, printed in login URLs.

A token given in the settings is always accepted for its role (and its hash
stored). A role with no stored token gets a fresh random one at start-up;
`rotate=True` (serve --new-tokens, demo) replaces the stored ones.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from dataclasses import dataclass, field

from server.api_models import Role
from server.settings import Settings
from server.store import Store


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


@dataclass
class TokenBook:
    """Hash -> role; `new_tokens` holds the plain tokens created in this start (for the login URLs)."""

    roles_by_hash: dict[str, Role] = field(default_factory=dict)
    new_tokens: dict[Role, str] = field(default_factory=dict)

    def role_of(self, token: str | None) -> Role | None:
        if not token:
            return None
        digest = hash_token(token)
        for known, role in self.roles_by_hash.items():
            if hmac.compare_digest(known, digest):
                return role
        return None


def prepare_tokens(store: Store, settings: Settings, rotate: bool = False) -> TokenBook:
    configured = {
        Role.OPERATOR: settings.operator_token,
        Role.OBSERVER: settings.observer_token,
        Role.VIEWER: settings.viewer_token,
    }
    book = TokenBook()
    with store.conn:
        if rotate:
            store.db.execute("DELETE FROM auth_tokens WHERE label = 'generated'")
        for role, secret in configured.items():
            if secret is not None:
                _store_hash(store, role, hash_token(secret.get_secret_value()), "config")
        for role in Role:
            have = store.db.execute(
                "SELECT count(*) FROM auth_tokens WHERE role = ?", [role.value]
            ).fetchone()[0]
            if not have:
                token = secrets.token_urlsafe(24)
                _store_hash(store, role, hash_token(token), "generated")
                book.new_tokens[role] = token
    for digest, role in store.db.execute("SELECT token_hash, role FROM auth_tokens").fetchall():
        book.roles_by_hash[digest] = Role(role)
    for role, secret in configured.items():
        if secret is not None:
            book.new_tokens.setdefault(role, secret.get_secret_value())
    return book


def _store_hash(store: Store, role: Role, digest: str, label: str) -> None:
    store.db.execute(
        "INSERT OR IGNORE INTO auth_tokens (role, token_hash, label, created_at) VALUES (?, ?, ?, ?)",
        [role.value, digest, label, time.time()],
    )


def login_urls(base_url: str, tokens: dict[Role, str]) -> dict[Role, str]:
    pages = {
        Role.OPERATOR: "/",
        Role.OBSERVER: "/observer.html",
        Role.VIEWER: "/",
        Role.PARTICIPANT: "/questionnaire.html",
    }
    return {role: f"{base_url}{pages[role]}?token={token}" for role, token in tokens.items()}
