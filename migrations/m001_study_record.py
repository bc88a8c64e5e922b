"""001: the whole study record (released; never edit, add a new migration instead).

Tables and columns are documented in docs/DATA.md. Times: `*_at` columns are
server wall-clock seconds since the Unix epoch (float); `time_s` columns are
session time in seconds, as in FACT's `time (s)`.
"""

from __future__ import annotations

from sqlite_utils import Database

from migrations import MIGRATIONS

# FACT robot-state columns kept as readable REAL columns in `frames`.
ROBOT_STATE_COLUMNS = (
    "base_linear",
    "base_angular",
    "arm_linear",
    "base_x",
    "base_y",
    "base_theta",
    "gripper_x",
    "gripper_y",
    "gripper_z",
    "gripper_qx",
    "gripper_qy",
    "gripper_qz",
    "gripper_qw",
    "handover_goal_x",
    "handover_goal_y",
    "handover_goal_z",
    "handover_goal_qx",
    "handover_goal_qy",
    "handover_goal_qz",
    "handover_goal_qw",
)

_SCHEMA = f"""
CREATE TABLE participants (
    id INTEGER PRIMARY KEY,
    code TEXT NOT NULL UNIQUE,          -- anonymous code, e.g. P07
    notes TEXT NOT NULL DEFAULT '',
    created_at REAL NOT NULL
);
CREATE TABLE models (
    version TEXT PRIMARY KEY,           -- immutable bundle version id
    parent TEXT REFERENCES models(version),
    path TEXT NOT NULL,
    fingerprint TEXT NOT NULL DEFAULT '',
    participant_id INTEGER REFERENCES participants(id),  -- set for personalised versions
    manifest TEXT NOT NULL DEFAULT '{{}}',   -- JSON: the bundle's manifest (preset, metrics, ...)
    created_at REAL NOT NULL
);
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    participant_id INTEGER REFERENCES participants(id),
    condition TEXT NOT NULL CHECK (condition IN ('teleop', 'assist', 'auto', 'imported')),
    robot_id TEXT NOT NULL DEFAULT '',
    model_version TEXT,
    source TEXT NOT NULL DEFAULT 'live' CHECK (source IN ('live', 'import')),
    source_name TEXT NOT NULL DEFAULT '',       -- imported file name (e.g. p1_2022-07-25)
    fact_header TEXT,                           -- header line of an imported file, verbatim
    fact_line_terminator TEXT NOT NULL DEFAULT '\r\n',
    started_at REAL NOT NULL,
    ended_at REAL,
    notes TEXT NOT NULL DEFAULT ''
);
CREATE TABLE stages (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    name TEXT NOT NULL,                 -- Preparation, Assembly, Painting, Questionnaire
    kind TEXT NOT NULL DEFAULT 'task' CHECK (kind IN ('task', 'pause')),
    start_time_s REAL NOT NULL,
    end_time_s REAL
);
CREATE TABLE episodes (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    number INTEGER NOT NULL,            -- FACT `episode`, counted from 0
    start_time_s REAL NOT NULL,
    end_time_s REAL,
    handover_type TEXT,
    otp TEXT,
    length_s REAL,
    pause_work_s REAL,                  -- time held at the participant's desk
    pause_storage_s REAL,               -- time at the storage desk
    UNIQUE (session_id, number)
);
-- One row per 0.1 s step: the FACT row of what the robot did and saw.
-- Pose (25 keypoints x x,y,z,confidence) and emotion (20 values) are
-- little-endian float64 blobs: compact, exact, fast to bulk-insert.
CREATE TABLE frames (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    step INTEGER NOT NULL,
    time_s REAL NOT NULL,
    episode INTEGER NOT NULL,
    status TEXT,
    handover_quality TEXT,
    handover_type TEXT,
    arm_status TEXT,
    base_status TEXT,
    handover_status TEXT,
    {", ".join(f"{c} REAL" for c in ROBOT_STATE_COLUMNS)},
    emotion BLOB NOT NULL,
    pose BLOB NOT NULL,
    verbatim TEXT,                      -- JSON {{file column: source text}} for cells not in canonical form
    UNIQUE (session_id, step)
);
-- Every pose frame as received from the robot (live sessions, 10-30 Hz).
CREATE TABLE pose_frames (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    seq INTEGER NOT NULL,
    robot_time REAL NOT NULL,
    received_at REAL NOT NULL,
    pose BLOB NOT NULL,
    UNIQUE (session_id, seq)
);
CREATE TABLE predictions (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    time_s REAL NOT NULL,
    created_at REAL NOT NULL,
    model_version TEXT NOT NULL,
    decision_point TEXT NOT NULL,
    classifier TEXT NOT NULL,           -- episode_start, transfer_start, transfer_complete, otp
    probabilities TEXT NOT NULL,        -- JSON list, class order as in the bundle
    thresholds TEXT NOT NULL,           -- JSON list
    vote_window_s REAL NOT NULL,
    decision TEXT                       -- class chosen by the rule, if any
);
CREATE TABLE proposals (
    id TEXT PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    prediction_id INTEGER REFERENCES predictions(id),
    created_at REAL NOT NULL,
    time_s REAL NOT NULL,
    decision_point TEXT NOT NULL,
    primitive TEXT NOT NULL,
    otp TEXT,
    confidence REAL,
    probabilities TEXT NOT NULL DEFAULT '{{}}',  -- JSON {{classifier: [p...]}}
    model_version TEXT,
    mode TEXT NOT NULL,
    expires_at REAL,
    status TEXT NOT NULL DEFAULT 'pending',       -- pending, approved, rejected, vetoed, expired, superseded, executed
    resolved_at REAL
);
CREATE TABLE decisions (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    proposal_id TEXT REFERENCES proposals(id),
    created_at REAL NOT NULL,
    time_s REAL NOT NULL,
    actor TEXT NOT NULL,                -- operator client id, or 'policy' in auto mode
    action TEXT NOT NULL,               -- approve, change_otp, reject, veto, hold, resume, reverse, manual, estop, reset, ...
    proposed_primitive TEXT,
    proposed_otp TEXT,
    executed_primitive TEXT,
    executed_otp TEXT,
    reaction_time_s REAL,               -- proposal shown -> operator acted
    details TEXT NOT NULL DEFAULT '{{}}'
);
CREATE TABLE commands (
    id TEXT PRIMARY KEY,                -- command id sent on the wire
    session_id INTEGER REFERENCES sessions(id),
    robot_id TEXT NOT NULL,
    decision_id INTEGER REFERENCES decisions(id),
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL,                 -- primitive or control
    name TEXT NOT NULL,                 -- APPROACH, REACH, ..., HOLD, ESTOP, ...
    otp TEXT,
    issued_at REAL NOT NULL,
    expires_at REAL NOT NULL,
    payload TEXT NOT NULL DEFAULT '{{}}'
);
CREATE TABLE acks (
    id INTEGER PRIMARY KEY,
    command_id TEXT NOT NULL,
    robot_id TEXT NOT NULL,
    received_at REAL NOT NULL,
    accepted INTEGER NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    robot_time REAL
);
CREATE TABLE events (
    id INTEGER PRIMARY KEY,
    session_id INTEGER REFERENCES sessions(id),
    robot_id TEXT NOT NULL DEFAULT '',
    created_at REAL NOT NULL,
    time_s REAL,
    kind TEXT NOT NULL,                 -- estop, estop_reset, fault, mode, lease, robot_lost, robot_found, malformed, stage
    details TEXT NOT NULL DEFAULT '{{}}'
);
-- Observer labels. An edit adds a row (revision + 1) and the newest revision counts.
CREATE TABLE annotations (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    episode INTEGER NOT NULL,
    revision INTEGER NOT NULL DEFAULT 1,
    quality TEXT CHECK (quality IN ('GOOD', 'BAD', 'NEUTRAL')),
    handover_type TEXT CHECK (handover_type IN ('ROBOT TO HUMAN', 'HUMAN TO ROBOT', 'BOTH')),
    errors TEXT NOT NULL DEFAULT '[]',  -- JSON list: timing_early, timing_late, wrong_location, no_reaction, other
    notes TEXT NOT NULL DEFAULT '',
    notes_time_s REAL,                  -- session time the note refers to
    author TEXT NOT NULL,
    created_at REAL NOT NULL,
    UNIQUE (session_id, episode, revision)
);
CREATE TABLE auth_tokens (
    id INTEGER PRIMARY KEY,
    role TEXT NOT NULL CHECK (role IN ('operator', 'observer', 'viewer')),
    token_hash TEXT NOT NULL UNIQUE,    -- sha256 hex of the token; tokens are never stored
    label TEXT NOT NULL DEFAULT '',
    created_at REAL NOT NULL
);
CREATE INDEX idx_predictions_session ON predictions(session_id, time_s);
CREATE INDEX idx_proposals_session ON proposals(session_id, created_at);
CREATE INDEX idx_decisions_session ON decisions(session_id, created_at);
CREATE INDEX idx_commands_session ON commands(session_id, issued_at);
CREATE INDEX idx_acks_command ON acks(command_id);
CREATE INDEX idx_events_session ON events(session_id, created_at);
CREATE INDEX idx_annotations_episode ON annotations(session_id, episode);
CREATE INDEX idx_episodes_session ON episodes(session_id, number);
"""


@MIGRATIONS(name="001_study_record")
def study_record(db: Database) -> None:
    # executescript would COMMIT the surrounding migration transaction: run statements one by one
    # (each ends with ";" at the end of a line).
    for statement in _SCHEMA.split(";\n"):
        if statement.strip():
            db.execute(statement)
