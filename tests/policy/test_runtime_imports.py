"""The server's policy path loads a bundle and steps a runner without importing torch (start-up cost)."""

import subprocess
import sys

CHECK = """
import sys
import numpy as np
from policy.bundle import default_bundle_path, load_bundle
from policy.runner import PolicyRunner
import server.server_runtime, server.live, server.policy_port
runner = PolicyRunner(load_bundle(default_bundle_path()))
print("torch" in sys.modules)
"""


def test_loading_a_bundle_and_the_server_modules_do_not_import_torch():
    out = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False", "torch was imported on the runtime path"
