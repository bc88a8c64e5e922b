"""The pages' hand-written JavaScript checked against the server's models (plain JS, no build step, so no
generated types): every REST call is a route of /openapi.json with that method and its body's keys are the
request model's fields; every WebSocket message the pages read is a `ServerMessage` type and the fields they
read of it exist; the enum values the pages list (qualities, OTPs, primitives, phases...) are the API's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from policy.vocabulary import NEEDS_OTP

WEB = Path(__file__).resolve().parents[1] / "web" / "js"
JS = {p.relative_to(WEB).as_posix(): p.read_text() for p in sorted(WEB.rglob("*.js"))}


@pytest.fixture(scope="module")
def openapi(tmp_path_factory) -> dict:
    from server.app import create_app
    from server.settings import Settings

    db = tmp_path_factory.mktemp("openapi") / "api.db"
    app = create_app(Settings(database=db, zenoh_enabled=False, scene_enabled=False, policy="constant"))
    return app.openapi()  # what GET /openapi.json serves


@pytest.fixture(scope="module")
def messages() -> dict:
    from server.api_models import SERVER_ADAPTER

    return SERVER_ADAPTER.json_schema(ref_template="#/components/schemas/{model}")


class Schema:
    """Follow `$ref`s and nullable `anyOf`s in one JSON schema document."""

    def __init__(self, document: dict):
        self.defs = document.get("components", {}).get("schemas", {}) | document.get("$defs", {})

    def alternatives(self, node: dict) -> list[dict]:
        if "$ref" in node:
            return self.alternatives(self.defs[node["$ref"].rsplit("/", 1)[1]])
        if "anyOf" in node or "oneOf" in node:
            return [a for alt in node.get("anyOf", node.get("oneOf")) for a in self.alternatives(alt)]
        return [] if node.get("type") == "null" else [node]

    def fields(self, node: dict) -> dict[str, dict]:
        return {k: v for alt in self.alternatives(node) for k, v in alt.get("properties", {}).items()}

    def field(self, model: str, *path: str) -> dict:
        node = {"$ref": f"#/{model}"}
        for name in path:
            node = self.fields(node)[name]
        return node

    def enum(self, node: dict) -> set[str]:
        values: set[str] = set()
        for alt in self.alternatives(node):
            values |= set(alt.get("enum", ())) | (self.enum(alt["items"]) if "items" in alt else set())
            if "const" in alt:
                values.add(alt["const"])
        return values


def _statement_literals(text: str, name: str, before: int) -> list[set[str]] | None:
    """The key sets of the object literals a body variable is built from (`const body = c ? {a} : {}` and
    later `body.b = ...`), or None if it is not built in this file (a function parameter)."""
    found = [m for m in re.finditer(rf"\b(?:const|let) {name} = ([^;]*);", text[:before])]
    if not found:
        return None
    definition = found[-1]
    literals = [_keys(lit) for lit in re.findall(r"\{[^{}]*\}", definition.group(1))]
    added = set(re.findall(rf"\b{name}\.(\w+) =", text[definition.end() : before]))
    return [keys | added for keys in literals]


def _keys(literal: str) -> set[str]:
    inner = literal.strip()[1:-1]
    return {part.split(":")[0].strip().strip('"') for part in inner.split(",") if part.strip()}


def _route(path: str) -> str:
    path = path.replace("${robotPath()}", "/api/robots/{}")
    path = re.sub(r"\$\{[^}]*\?[^}]*\}$", "", path)  # an optional query string
    path = re.sub(r"\$\{[^}]*\}", "{}", path.split("?")[0])
    return path


def _rest_calls() -> list[tuple[str, str, str, str | None, int]]:
    """(file, method, route with {} for parameters, body expression or None, offset) of every call."""
    calls = []
    call = re.compile(r"""\bapi\("(GET|POST|PUT|DELETE)",\s*(`[^`]*`|"[^"]*")(?:,\s*(\{[^{}]*\}|[\w.]+))?""")
    for name, text in JS.items():
        for m in call.finditer(text):
            calls.append((name, m.group(1), _route(m.group(2)[1:-1]), m.group(3), m.start()))
        for m in re.finditer(r"""\bfetch\((`/api[^`]*`|"/api[^"]*")""", text):
            calls.append((name, "GET", _route(m.group(1)[1:-1]), None, m.start()))
    return calls


def test_every_rest_call_is_a_route_with_that_method_and_its_body_the_request_model(openapi):
    schema = Schema(openapi)
    routes = {re.sub(r"\{[^}]+\}", "{}", path): ops for path, ops in openapi["paths"].items()}
    calls = _rest_calls()
    assert len(calls) >= 30, calls
    checked_bodies = 0
    for name, method, route, body, at in calls:
        assert route in routes, f"{name}: {method} {route} is not a route of /openapi.json"
        operation = routes[route].get(method.lower())
        assert operation is not None, f"{name}: {route} has no {method}"
        if body is None:
            continue
        if body.startswith("{"):
            literals = [_keys(body)]
        else:
            literals = _statement_literals(JS[name], body, at)
            if literals is None:  # built by a caller elsewhere: the enum and field tests below cover it
                continue
        request = operation.get("requestBody", {}).get("content", {}).get("application/json", {})
        known = set(schema.fields(request["schema"])) if request else set()  # no body model: send `{}`
        for keys in literals:
            assert keys <= known, (
                f"{name}: {method} {route} sends {sorted(keys - known)}; the model has {sorted(known)}"
            )
            checked_bodies += 1
    assert checked_bodies >= 12


def _cases(text: str) -> dict[str, str]:
    """The body of each `case "type":` of state.js's `applyMessage` switch."""
    switch = text[text.index("switch (msg.type)") :]
    parts = re.split(r'case "(\w+)":', switch[: switch.index("default:")])
    return dict(zip(parts[1::2], parts[2::2]))


def test_every_message_the_pages_read_is_a_server_message_with_those_fields(messages):
    schema = Schema(messages)
    types = set(messages["discriminator"]["mapping"])
    cases = _cases(JS["state.js"])
    assert {"snapshot", "robot", "robot_state", "proposal", "command"} <= set(cases)
    for kind, body in cases.items():
        assert kind in types, f"state.js handles {kind!r}, not a ServerMessage type ({sorted(types)})"
        model = messages["discriminator"]["mapping"][kind].rsplit("/", 1)[1]
        fields = schema.fields({"$ref": f"#/{model}"})
        for field in re.findall(r"\bmsg\.(\w+)", body):
            assert field in fields, f"state.js reads {kind}.{field}; {model} has {sorted(fields)}"
        for field, sub in re.findall(r"\bmsg\.(\w+)\.(\w+)", body):
            assert sub in schema.fields(fields[field]), f"state.js reads {kind}.{field}.{sub}"
        for var, field in re.findall(r"const (\w+) = msg\.(\w+);", body):
            for sub in re.findall(rf"\b{var}\.(\w+)", body):
                assert sub in schema.fields(fields[field]), f"state.js reads {kind}.{field}.{sub} (as {var})"
    urgent = re.search(r"const URGENT = new Set\(\[([^\]]*)\]\)", JS["operator.js"]).group(1)
    for kind in re.findall(r'"(\w+)"', urgent) + ["pong"]:
        assert kind in types, f"operator.js names the message type {kind!r}"


def _strings(name: str, const: str) -> list[str]:
    found = re.search(rf"const {const} = (\[[^\]]*\]|\{{[^}}]*\}})", JS[name], re.S)
    assert found, f"{name} has no const {const}"
    text = found.group(1)
    if text.startswith("{"):  # an object: its values
        return re.findall(r':\s*"([^"]*)"', text)
    return re.findall(r'"([^"]*)"', text)


def _label_keys(group: str) -> set[str]:
    body = re.search(rf"\b{group}: \{{([^}}]*)\}}", JS["dom.js"], re.S).group(1)
    return {k.strip('"') for k in re.findall(r'("[^"]+"|\w+):', body)}


def test_the_values_the_pages_list_are_the_apis(openapi):
    schema = Schema(openapi)
    quality = schema.enum(schema.field("AnnotationIn", "quality"))
    handover_type = schema.enum(schema.field("AnnotationIn", "handover_type"))
    errors = schema.enum(schema.field("AnnotationIn", "errors"))
    primitive = schema.enum(schema.field("ManualPrimitiveIn", "primitive"))
    otp = schema.enum(schema.field("ManualPrimitiveIn", "otp"))
    control = schema.enum(schema.field("ControlIn", "control"))
    stages = schema.enum(schema.field("StageIn", "name"))
    phases = schema.enum(schema.field("RobotView", "state", "status"))
    points = schema.enum(schema.field("ProposalView", "decision_point"))
    assert set(_strings("observer/card.js", "QUALITIES")) == quality == _label_keys("quality")
    assert set(_strings("observer/card.js", "TYPES")) == handover_type == _label_keys("type")
    assert set(_strings("observer/card.js", "ERRORS")) == errors == _label_keys("errors")
    assert set(_strings("operator/panels.js", "OTPS")) == otp
    assert set(_strings("operator/panels.js", "PHASES")) == phases
    assert set(_strings("operator/keys.js", "CONTROL_KEYS")) == control
    assert set(_strings("operator/keys.js", "MANUAL_KEYS")) == primitive == _label_keys("primitive")
    assert set(_strings("operator/keys.js", "OTP_KEYS")) == otp
    assert set(_strings("operator/episodes.js", "TASK_STAGES")) == stages - {"Questionnaire"}
    assert _label_keys("decisionPoint") == points
    needs_otp = re.search(r"const needsOtp = ([^;]*);", JS["operator/actions.js"]).group(1)
    assert set(re.findall(r'"(\w+)"', needs_otp)) == {p.value for p in NEEDS_OTP}


def test_the_decision_actions_the_pages_compare_with_are_the_vocabularys():
    from policy.vocabulary import DecisionAction

    compared = {m for text in JS.values() for m in re.findall(r'\.action\s*===?\s*"(\w+)"', text)}
    assert compared, "no decision action compared in web/js (the pattern went stale)"
    assert compared <= {a.value for a in DecisionAction}
