"""Messages built from the study record for the hub: the snapshot, sessions and annotations as they change."""

from __future__ import annotations

from server import study
from server.api_models import (
    AnnotationIn,
    AnnotationMsg,
    AnnotationView,
    Role,
    SessionMsg,
    SessionView,
    SnapshotMsg,
)


def snapshot(runtime, role: Role, client_id: str, host: str | None = None) -> SnapshotMsg:
    active = runtime.read(lambda s: study.sessions(s, active_only=True))
    ids = [s.id for s in active]
    return SnapshotMsg(
        role=role,
        client_id=client_id,
        config=runtime.config_view(host),
        robots=[live.view() for _, live in sorted(runtime.lives.items())],
        sessions=active,
        episodes=runtime.read(lambda s: study.episodes(s, ids)),
        annotations=runtime.read(lambda s: study.latest_annotations(s, ids)),
    )


def announce_session(runtime, session_id: int) -> SessionView:
    view = runtime.read(lambda s: study.session_view(s, session_id))
    runtime.hub.publish(SessionMsg(session=view))
    return view


async def announce_annotation(
    runtime, session_id: int, episode: int, update: AnnotationIn, author: str
) -> AnnotationView:
    person = runtime.people.name(author)  # the name the observer gave at login (server/people.py)
    view = await runtime.recorder.durable(
        lambda s: study.add_annotation(s, session_id, episode, update, author, person)
    )
    runtime.hub.publish(AnnotationMsg(annotation=view))
    return view
