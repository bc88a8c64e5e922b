"""Zenoh link settings: peer mode, explicit endpoints, no multicast, config files, clear errors."""

from __future__ import annotations

import asyncio
import json

import pytest

from robot_bridge.link import LinkConfig, LinkConfigError, build_zenoh_config, to_loop, to_queue


def test_defaults_are_peer_mode_without_multicast_and_with_explicit_endpoints():
    config = build_zenoh_config(LinkConfig(connect=("tcp/127.0.0.1:7447",), listen=("tcp/127.0.0.1:7448",)))
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7448"]


def test_config_file_is_loaded_and_endpoints_override_it(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] }, '
        'transport: { auth: { usrpwd: { user: "server", password: "pw" } } } }'
    )
    config = build_zenoh_config(LinkConfig(connect=("tcp/127.0.0.1:9",), config_file=path))
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    assert json.loads(config.get_json("transport/auth/usrpwd/user")) == "server"


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(mode="router2"), "mode"),
        (dict(connect=("127.0.0.1:7447",)), "proto"),
        (dict(config_file="/nonexistent/z.json5"), "does not exist"),
    ],
)
def test_bad_settings_are_named(kwargs, fragment):
    with pytest.raises(LinkConfigError, match=fragment):
        LinkConfig(**kwargs)


def test_a_broken_config_file_is_named(tmp_path):
    path = tmp_path / "broken.json5"
    path.write_text("{ mode: ")
    with pytest.raises(LinkConfigError, match="broken.json5"):
        build_zenoh_config(LinkConfig(config_file=path))


def test_zenoh_thread_callbacks_reach_the_event_loop():
    async def scenario():
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue = asyncio.Queue()
        got = []
        import threading

        cb = to_loop(loop, got.append)
        put = to_queue(loop, queue)
        thread = threading.Thread(target=lambda: (cb(1), put(2)))
        thread.start()
        thread.join()
        assert await asyncio.wait_for(queue.get(), 1.0) == 2
        assert got == [1]
        return cb

    late = asyncio.run(scenario())
    late(3)  # after the loop closed: dropped quietly


def test_the_mode_comes_from_the_link_else_the_config_file_else_peer(tmp_path):
    behind_a_router = tmp_path / "client.json5"
    behind_a_router.write_text('{ mode: "client" }')
    mode = lambda link: json.loads(build_zenoh_config(link).get_json("mode"))  # noqa: E731
    assert mode(LinkConfig()) == "peer"
    assert mode(LinkConfig(config_file=behind_a_router)) == "client"  # the file's mode is kept
    assert mode(LinkConfig(config_file=behind_a_router, mode="router")) == "router"
