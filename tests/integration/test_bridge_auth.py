"""A secured link (examples/zenoh-secure): TLS + user/password + access control on the command keys.

The bridge runs with the example robot config; peers connect with the example
server config, with TLS trust but no password, and as the ACL-restricted
"observer". Only the server reaches the robot's command keys.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from robot_bridge.primitives import Control
from tests.integration.bridge_rig import (
    REPO,
    Observer,
    start_bridge_and_observer,
    wait_until,
    write_fact_file,
)

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make test certificates"),
]
EXAMPLES = REPO / "examples" / "zenoh-secure"
PLACEHOLDER_DIR = "/etc/handover-console"


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def make_certificates(folder: Path) -> None:
    """A throwaway CA and two leaf certificates for 127.0.0.1 / localhost."""
    tls = folder / "tls"
    tls.mkdir(parents=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl(
        "req",
        "-x509",
        *ec,
        "-keyout",
        "ca-key.pem",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=test-ca",
        cwd=tls,
    )
    (tls / "leaf.ext").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    for name in ("robot", "server"):
        _openssl(
            "req", *ec, "-keyout", f"{name}-key.pem", "-out", f"{name}.csr", "-subj", "/CN=localhost", cwd=tls
        )
        _openssl(
            "x509",
            "-req",
            "-in",
            f"{name}.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca-key.pem",
            "-CAcreateserial",
            "-out",
            f"{name}.pem",
            "-days",
            "2",
            "-extfile",
            "leaf.ext",
            cwd=tls,
        )


def localise(example: str, folder: Path, drop_usrpwd: bool = False, user: str | None = None) -> Path:
    """The example config with its placeholder paths pointed at `folder` (and optionally no password)."""
    text = (EXAMPLES / example).read_text().replace(PLACEHOLDER_DIR, str(folder))
    if user:
        text = text.replace('user: "server"', f'user: "{user}"').replace(
            "CHANGE-ME-server", f"CHANGE-ME-{user}"
        )
    if drop_usrpwd:
        start = text.index("    auth: {")
        end = text.index("    },\n  },", start) + len("    },\n")
        text = text[:start] + text[end:]
        assert "usrpwd" not in text
    out = folder / f"{Path(example).stem}-{user or ('nopass' if drop_usrpwd else 'as-is')}.json5"
    out.write_text(text)
    return out


@pytest.fixture
def secured(tmp_path):
    make_certificates(tmp_path)
    shutil.copy(EXAMPLES / "credentials.txt", tmp_path / "credentials.txt")
    robot_config = localise("robot.json5", tmp_path)
    fact = write_fact_file(tmp_path / "p4.csv")
    bridge, server = start_bridge_and_observer(
        "fetch1",
        "replay",
        "--file",
        str(fact),
        "--zenoh-config",
        str(robot_config),
        config_file=localise("server.json5", tmp_path),
        server_id="lab-server",
        scheme="tls",
    )
    yield tmp_path, bridge, server
    server.close()
    bridge.stop()


def _accepted(server: Observer) -> int:
    info = server.client.query_info(timeout=2.0)
    assert info is not None
    return info.counters.accepted + info.counters.refused


def test_the_credentialed_server_commands_the_robot_over_tls(secured):
    _, _, server = secured
    ack = server.client.send_and_wait(Control.RESUME, timeout=3.0)
    assert ack is not None and ack.accepted
    server.states.wait_for(lambda s: not s.held, 3.0, "the replay playing")


def test_a_peer_without_the_password_opens_a_session_but_cannot_command(secured):
    folder, bridge, server = secured
    intruder = Observer(
        bridge.endpoint,
        "fetch1",
        config_file=localise("server.json5", folder, drop_usrpwd=True),
        server_id="intruder",
    )
    try:
        assert intruder.client.send_and_wait(Control.RESUME, timeout=1.0) is None
        assert intruder.client.query_info(timeout=0.5) is None
        assert intruder.states.snapshot() == [] and intruder.alive.snapshot() == []
    finally:
        intruder.close()
    assert _accepted(server) == 0  # nothing of the intruder's reached the robot
    assert server.states.snapshot()[-1].held  # the replay never started


def test_an_authenticated_observer_is_denied_the_command_keys_by_access_control(secured):
    folder, bridge, server = secured
    observer = Observer(
        bridge.endpoint,
        "fetch1",
        config_file=localise("server.json5", folder, user="observer"),
        server_id="observer",
    )
    try:
        observer.wait_robot_alive(timeout=10.0)
        wait_until(lambda: observer.states.snapshot(), 5.0, "state reaching the observer")  # it may watch
        assert observer.client.send_and_wait(Control.RESUME, timeout=1.0) is None  # but not command
    finally:
        observer.close()
    assert _accepted(server) == 0
    assert server.states.snapshot()[-1].held
