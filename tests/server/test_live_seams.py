"""The typed seams of the live loop: what the operator actions use of their LiveSession, and PolicyLike."""

from __future__ import annotations

import ast
import inspect

import pytest

from policy.bundle import default_bundle_path, load_bundle
from policy.runner import PolicyRunner
from server import live_actions, live_commands
from server.hot_swap import HotSwapError, ensure_swappable
from server.live import LiveSession
from server.live_actions import OperatorActions
from server.live_commands import CommandPath
from server.policy_port import ConstantPolicy, PolicyLike
from tests.server.live_fakes import Rig, make_settings

MIXINS = [(live_actions, OperatorActions), (live_commands, CommandPath)]


def _declared_and_used(module=live_actions, mixin=OperatorActions) -> tuple[set[str], set[str], set[str]]:
    """(attributes declared, methods declared for LiveSession to define, names the mixin uses on `self`);
    a mixin also has what its base mixin declares (OperatorActions builds on CommandPath)."""
    tree = ast.parse(inspect.getsource(module))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == mixin.__name__)
    attributes = {n.target.id for n in cls.body if isinstance(n, ast.AnnAssign)}
    stubs = {
        f.name
        for block in cls.body
        if isinstance(block, ast.If)  # `if TYPE_CHECKING:`
        for f in block.body
        if isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef)
    }
    used = {
        n.attr
        for n in ast.walk(cls)
        if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "self"
    }
    for base_module, base in MIXINS:
        if base is not mixin and issubclass(mixin, base):
            base_attributes, base_stubs, _ = _declared_and_used(base_module, base)
            attributes, stubs = attributes | base_attributes, stubs | base_stubs
    return attributes, stubs, used


@pytest.mark.parametrize(("module", "mixin"), MIXINS, ids=["actions", "commands"])
def test_every_session_name_a_mixin_uses_is_declared(module, mixin):
    attributes, stubs, used = _declared_and_used(module, mixin)
    own = {name for cls in mixin.__mro__ for name, value in vars(cls).items() if callable(value)}
    assert used - own - attributes - stubs == set()  # nothing taken from LiveSession undeclared
    assert stubs and stubs <= set(vars(LiveSession))  # the declared methods are LiveSession's


def test_the_command_path_is_its_own_module():
    assert "_issue" in vars(CommandPath) and "_decision" in vars(CommandPath)
    assert issubclass(LiveSession, CommandPath) and "_issue" not in vars(LiveSession)


@pytest.mark.parametrize(("module", "mixin"), MIXINS, ids=["actions", "commands"])
def test_a_live_session_has_every_declared_attribute(tmp_path, module, mixin):
    attributes, _, _ = _declared_and_used(module, mixin)
    rig = Rig(make_settings(tmp_path))
    try:
        missing = [name for name in sorted(attributes) if not hasattr(rig.live, name)]
        assert missing == []
    finally:
        rig.close()


def test_both_policies_have_everything_policy_like_names_so_nobody_probes():
    names = [n for n in dir(PolicyLike) if not n.startswith("_")] + ["vote_window_s", "thresholds", "bundle"]
    bundle = load_bundle(default_bundle_path())
    runner = PolicyRunner(bundle, "r1")
    assert [n for n in names if not hasattr(runner, n)] == []
    assert runner.bundle is bundle and runner.model_version == bundle.version
    constant = ConstantPolicy("r1")
    assert [n for n in names if not hasattr(constant, n)] == []
    assert constant.bundle is None and constant.model_version == "constant-1"
    constant.reset()  # keeps no window: nothing to forget
    with pytest.raises(ValueError, match="no model to swap"):
        constant.set_bundle(object())


def test_a_policy_without_a_model_is_refused_a_hot_swap(tmp_path):
    rig = Rig(make_settings(tmp_path))
    try:
        with pytest.raises(HotSwapError, match="ConstantPolicy, which has no model to swap"):
            ensure_swappable(rig.live)
    finally:
        rig.close()
