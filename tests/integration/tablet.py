"""The questionnaire tablet's token: generated on the server's first start and printed in its login URL."""

from __future__ import annotations

import re

from tests.integration.bridge_rig import wait_until


def participant_token(server) -> str:
    line = wait_until(
        lambda: next((x for x in server.lines if "questionnaire.html?token=" in x), None),
        10,
        "the participant's login URL",
    )
    return re.search(r"token=(\S+)", line)[1]
