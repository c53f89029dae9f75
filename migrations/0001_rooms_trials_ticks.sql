-- Rooms, their seats, trials with provenance, every tick, events, client timing samples.

CREATE TABLE rooms (
    id          INTEGER PRIMARY KEY,
    kind        TEXT NOT NULL,             -- solo | aa | human-human | human-aa | aa-aa
    spec        TEXT NOT NULL,             -- JSON: the room request as resolved
    created_at  TEXT NOT NULL,
    ended_at    TEXT,
    end_reason  TEXT
);

CREATE TABLE seats (
    room_id     INTEGER NOT NULL REFERENCES rooms(id),
    herder      INTEGER NOT NULL,          -- herder slot
    kind        TEXT NOT NULL,             -- human | artificial
    token_hash  TEXT,                      -- SHA-256 of the participant token (humans)
    policy      TEXT,                      -- AA policy name
    PRIMARY KEY (room_id, herder)
);

CREATE TABLE trials (
    id                  INTEGER PRIMARY KEY,
    room_id             INTEGER NOT NULL REFERENCES rooms(id),
    trial_index         INTEGER NOT NULL,  -- position in the room's run
    condition_source    TEXT NOT NULL,     -- condition file name
    condition_trial_id  INTEGER NOT NULL,  -- trial_id in that file
    seed                INTEGER NOT NULL,
    time_limit_s        REAL NOT NULL,
    agents              TEXT NOT NULL,     -- JSON provenance: per herder slot kind, policy, DPMP params
    params              TEXT NOT NULL,     -- JSON WorldParams
    outcome             TEXT NOT NULL DEFAULT 'running', -- running | contained | timeout | interrupted
    end_reason          TEXT,
    started_at          TEXT NOT NULL,
    ended_at            TEXT,
    duration_s          REAL,
    ticks               INTEGER            -- ticks stepped
);
CREATE INDEX trials_room ON trials(room_id);

-- One row per tick of a trial; the agents of that tick as JSON arrays:
-- herders [[x, y, heading, vx, vy, keys|null, target|null], ...],
-- targets [[x, y, vx, vy, contained], ...]. Tick 0 is the start state.
CREATE TABLE ticks (
    trial_id    INTEGER NOT NULL REFERENCES trials(id),
    tick        INTEGER NOT NULL,
    herders     TEXT NOT NULL,
    targets     TEXT NOT NULL,
    PRIMARY KEY (trial_id, tick)
) WITHOUT ROWID;

CREATE TABLE events (
    id          INTEGER PRIMARY KEY,
    room_id     INTEGER NOT NULL,
    trial_id    INTEGER,
    tick        INTEGER,
    at          TEXT NOT NULL,
    kind        TEXT NOT NULL,
    data        TEXT NOT NULL
);
CREATE INDEX events_trial ON events(trial_id);

CREATE TABLE client_samples (
    id          INTEGER PRIMARY KEY,
    room_id     INTEGER NOT NULL,
    herder      INTEGER,
    at          TEXT NOT NULL,
    rtt_ms      REAL NOT NULL,
    offset_ms   REAL NOT NULL
);
