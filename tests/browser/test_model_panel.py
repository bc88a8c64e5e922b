"""The console's Model panel: switch the robot's model version from the select, start a retraining job,
personalise for the active session's participant."""

from __future__ import annotations

import pytest

from policy.bundle import load_bundle
from server.store import open_store
from server.training_data import register_model
from tests.browser.lab import open_console, start_server, wait_rows
from tests.learning.bundles import eager_bundle


@pytest.fixture(scope="module")
def other_bundle(tmp_path_factory):
    return load_bundle(eager_bundle(tmp_path_factory.mktemp("bundles") / "eager", seed=11))


@pytest.fixture(scope="module")
def other_version(other_bundle) -> str:
    return other_bundle.version


@pytest.fixture(scope="module")
def server(tmp_path_factory, other_bundle):
    tmp = tmp_path_factory.mktemp("model-panel")
    store = open_store(tmp / "study.db")  # a second version registered before the server starts
    register_model(store, other_bundle)
    store.close()
    server = start_server(tmp, policy="bundle")
    yield server
    server.stop()


def test_switching_the_version_in_the_select_changes_the_robots_model(
    pages, server, robot, other_version, screenshot_dir
):
    default = server.robot(robot)["model_version"]
    page = open_console(pages, server, robot)
    page.wait_for_selector(f"#model-current:text('{default}')")
    # the default bundle's recommended floor, shown beside the version (the setting is unset)
    page.wait_for_selector("#model-floor:text('episode start 0.97')")
    assert "the model's" in page.inner_text("#model-floor")
    page.wait_for_selector(f"#model-select option[value='{other_version}']", state="attached")
    assert page.is_disabled("#model-switch")  # the running version is selected: nothing to switch to
    page.select_option("#model-select", other_version)
    page.click("#model-switch")
    page.wait_for_selector(f"#model-current:text('{other_version}')")
    page.wait_for_selector("#model-floor:text('none recorded')")  # the swapped-in bundle records none
    assert server.robot(robot)["model_version"] == other_version
    swaps = wait_rows(
        server, "SELECT details FROM events WHERE kind = 'model_swap' AND robot_id = ?", (robot,)
    )
    assert len(swaps) == 1 and other_version in swaps[0]["details"]
    assert "running" in page.inner_text(f"#model-select option[value='{other_version}']")
    page.locator("#model-panel").screenshot(path=str(screenshot_dir / "model-panel.png"))


def test_retrain_button_shows_the_jobs_result(pages, server, robot):
    page = open_console(pages, server, robot)
    assert page.is_hidden("#personalise-start")  # an automatic session has no participant to personalise for
    page.click("#retrain-start")
    # Only the open (still recording) session exists: the job ends failed, with the reason on the panel.
    page.wait_for_selector("#retrain-status:text('no finished session')", timeout=20_000)
    assert "failed" in page.inner_text("#retrain-status")
    page.wait_for_selector("#retrain-start:enabled")


def test_personalise_button_adapts_for_the_sessions_participant(pages, server, robot):
    page = open_console(pages, server, robot)
    page.fill("#participant-code", "P-K1")  # the session started from the console, as a researcher does
    page.click("#session-form button[type=submit]")
    page.wait_for_selector("#personalise-start:text('Personalise for P-K1'):enabled")
    page.click("#personalise-start")
    # Their first episode has not ended yet: the job fails with that reason, shown where retraining shows its own.
    page.wait_for_selector("#retrain-status:text('has no finished episode')", timeout=20_000)
    assert "failed: participant 'P-K1'" in page.inner_text("#retrain-status")
    page.wait_for_selector("#personalise-start:enabled")
    job = server.get("/api/models/retrain").json()[0]
    assert (job["kind"], job["participant"]) == ("personalise", "P-K1")
    assert job["base_version"] == server.robot(robot)["model_version"]  # the version this robot runs
