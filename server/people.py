"""People: the name each browser gives at login, so the record says who decided, labelled, held the lease.

The pages send the name with every request (`X-Person` header, URL-encoded, or
the WebSocket's `person` query parameter); `PersonBook` remembers the latest name
of each client id, and the live loop writes it beside the client id into
decisions (`details.person`), lease and e-stop events and annotations.
"""

from __future__ import annotations

from urllib.parse import unquote

MAX_NAME = 64


def clean_person(raw: str | None) -> str | None:
    """A display name from a header or query value: URL-decoded, printable, single-spaced, at most 64 chars."""
    if not raw:
        return None
    text = unquote(raw)
    text = " ".join("".join(ch if ch.isprintable() else " " for ch in text).split())[:MAX_NAME].strip()
    return text or None


class PersonBook:
    """client id -> the name its browser last sent (none for scripts that send no name)."""

    def __init__(self) -> None:
        self._names: dict[str, str] = {}

    def note(self, client_id: str, person: str | None) -> None:
        if person:
            self._names[client_id] = person

    def name(self, client_id: str | None) -> str | None:
        return self._names.get(client_id) if client_id else None

    def names(self, *client_ids: str | None) -> dict[str, str]:
        return {c: self._names[c] for c in client_ids if c and c in self._names}

    def stamp(self, details: dict) -> dict:
        """An event's details with `person`: the name of its acting client (`by`, `holder` or `released_by`),
        and `taken_from_person` on a lease take-over."""
        keys = [k for k in ("by", "holder", "released_by") if k in details]
        if not keys:
            return details  # robot lost / found, faults, ...: no person acted
        out = {
            **details,
            "person": details.get("person") or self.name(details[keys[0]] or details.get(keys[-1])),
        }
        if details.get("taken_from"):
            out["taken_from_person"] = self.name(details["taken_from"])
        return out
