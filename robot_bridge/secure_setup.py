"""Throwaway secure-link material: a test CA, certificates, passwords and localised copies of the shipped
Zenoh configs (examples/zenoh-secure/). Used by `handover-console demo --secure` and the secure-link tests.

Everything here is TEST-ONLY: the keys are generated at run time into a folder of the caller's choosing
(never committed), the passwords are random. A lab makes its own CA and passwords (README.md there).
Needs the `openssl` command.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "zenoh-secure"
PLACEHOLDER_DIR = "/etc/handover-console"
EXAMPLE_ROBOT = "fetch1"
# certificate file (tls/<file>.pem, tls/<file>-key.pem) -> its common name: the identity access control checks
CERTIFICATES = {"robot": EXAMPLE_ROBOT, "server": "server", "observer": "observer", "router": "router"}


class SecureSetupError(RuntimeError):
    """The secure-link material cannot be made (e.g. no openssl); the text says what to do."""


def _openssl(*args: str, cwd: Path) -> None:
    if shutil.which("openssl") is None:
        raise SecureSetupError(
            "the secure link's test certificates need the `openssl` command; install OpenSSL"
        )
    done = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SecureSetupError(f"openssl {args[0]} failed: {done.stderr.strip()[-300:]}")


def make_test_certificates(folder: Path, names: dict[str, str] | None = None, days: int = 2) -> Path:
    """A TEST-ONLY CA (`tls/ca.pem`) and one certificate per `file -> common name` (`tls/<file>.pem` +
    `-key.pem`, valid for localhost and 127.0.0.1). Keys are written 0600. Returns the `tls` folder."""
    names = CERTIFICATES if names is None else names
    tls = Path(folder) / "tls"
    tls.mkdir(parents=True, exist_ok=True)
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
        str(days),
        "-subj",
        "/CN=handover-console TEST-ONLY CA",
        cwd=tls,
    )
    (tls / "leaf.ext").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    for name, common_name in names.items():
        _openssl(
            "req",
            *ec,
            "-keyout",
            f"{name}-key.pem",
            "-out",
            f"{name}.csr",
            "-subj",
            f"/CN={common_name}",
            cwd=tls,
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
            str(days),
            "-extfile",
            "leaf.ext",
            cwd=tls,
        )
    for key in tls.glob("*-key.pem"):
        key.chmod(0o600)
    return tls


def localise(
    example: str,
    folder: Path,
    *,
    out: Path | None = None,
    user: str | None = None,
    password: str | None = None,
    certificate: str | None = None,
    drop_usrpwd: bool = False,
    no_access_control: bool = False,
    connect: list[str] | None = None,
    relay: str | None = None,
) -> Path:
    """A copy of examples/zenoh-secure/<example> with its placeholder paths pointed at `folder`.

    `user`/`password` replace the file's own, `certificate` names another `tls/<name>.pem` pair,
    `drop_usrpwd` removes the user/password block, `no_access_control` turns the file's own ACL off (what
    a rogue peer would do), `connect` replaces the connect endpoints, `relay` (a router's certificate
    common name) puts the file in client mode (a Zenoh router routes clients, not peers, since 1.9) and
    trusts the router as the file's first access-control subject (the robot or server behind it)."""
    text = (EXAMPLES / example).read_text().replace(PLACEHOLDER_DIR, str(folder))
    if user is not None:
        text = re.sub(r'user: "[^"]*"', f'user: "{user}"', text, count=1)
    if password is not None:
        text = re.sub(r'password: "[^"]*"', f'password: "{password}"', text, count=1)
    if certificate is not None:
        text = re.sub(
            r"/tls/(robot|server)(-key)?\.pem", lambda m: f"/tls/{certificate}{m.group(2) or ''}.pem", text
        )
    if drop_usrpwd:
        text, n = re.subn(r"\n    auth: \{\n      usrpwd: \{.*?\n      \},\n    \},", "", text, flags=re.S)
        if n != 1 or "usrpwd" in text:
            raise SecureSetupError(f"{example}: could not find its transport/auth/usrpwd block")
    if no_access_control:
        text = text.replace("access_control: {\n    enabled: true,", "access_control: {\n    enabled: false,")
    if connect is not None:
        endpoints = ", ".join(f'"{e}"' for e in connect)
        text = re.sub(
            r"connect: \{ endpoints: \[[^\]]*\] \}", f"connect: {{ endpoints: [{endpoints}] }}", text
        )
    if relay is not None:
        text, n = re.subn(
            r'cert_common_names: \["([^"]+)"\]', rf'cert_common_names: ["\1", "{relay}"]', text, count=1
        )
        text, m = re.subn(r'\n  mode: "peer",', '\n  mode: "client",', text, count=1)  # routers route clients
        if n != 1 or m != 1:
            raise SecureSetupError(
                f"{example}: no peer mode and access-control subject to relay through {relay!r}"
            )
    out = Path(out) if out is not None else Path(folder) / example
    out.write_text(text)
    return out


@dataclass(frozen=True)
class SecureLink:
    """Localised configs for one robot and one server, with fresh passwords and certificates."""

    folder: Path
    robot_config: Path
    server_config: Path
    credentials: Path
    passwords: dict[str, str]
    router_config: Path | None = None


def write_secure_link(folder: Path, robot_id: str = EXAMPLE_ROBOT, via_router: bool = False) -> SecureLink:
    """Certificates, random passwords, credentials and the shipped robot/server configs, all under `folder`
    (TEST-ONLY material: `handover-console demo --secure` and the tests). `robot_id` replaces "fetch1".
    `via_router`: also the shipped router.json5, and the robot and server trust the router (CN=router)
    as each other (docs/NETWORK.md)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    make_test_certificates(folder, {**CERTIFICATES, "robot": robot_id})
    users = (robot_id, "server", "observer", *(("router",) if via_router else ()))
    passwords = {user: secrets.token_urlsafe(18) for user in users}
    credentials = folder / "credentials.txt"
    credentials.write_text("".join(f"{user}:{pw}\n" for user, pw in passwords.items()))
    os.chmod(credentials, 0o600)
    configs = []
    examples = [
        ("robot.json5", robot_id),
        ("server.json5", "server"),
        *([("router.json5", "router")] if via_router else []),
    ]
    relay = "router" if via_router else None
    for example, user in examples:
        path = localise(
            example, folder, user=user, password=passwords[user], relay=None if user == "router" else relay
        )
        path.write_text(
            path.read_text()
            .replace(f"/{EXAMPLE_ROBOT}/", f"/{robot_id}/")
            .replace(f'"{EXAMPLE_ROBOT}"', f'"{robot_id}"')
        )
        os.chmod(path, 0o600)
        configs.append(path)
    return SecureLink(
        folder, configs[0], configs[1], credentials, passwords, configs[2] if via_router else None
    )
