"""003: who did it and in which mode (released; never edit).

- `decisions.mode`, `decisions.person`: the autonomy mode in force and the name
  the operator gave at login, read from the decision's `details` (generated
  columns: the writer keeps writing `details` alone).
- `annotations.person`: the observer's name (`author` stays the tab's client id).
- `episodes.mode`: the mode in force when the episode started; `episodes.modes`:
  every mode in force during it, in order, joined by `+` (`teleop+assist`).
"""

from __future__ import annotations

from sqlite_utils import Database

from migrations import MIGRATIONS


@MIGRATIONS(name="003_people_modes")
def people_modes(db: Database) -> None:
    for column in ("mode", "person"):
        db.execute(
            f"ALTER TABLE decisions ADD COLUMN {column} TEXT"
            f" GENERATED ALWAYS AS (json_extract(details, '$.{column}')) VIRTUAL"
        )
    db.execute("ALTER TABLE annotations ADD COLUMN person TEXT")
    db.execute("ALTER TABLE episodes ADD COLUMN mode TEXT")
    db.execute("ALTER TABLE episodes ADD COLUMN modes TEXT")
