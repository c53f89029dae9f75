-- Study designs, their scheduled slots, and each participant's place in a study.
CREATE TABLE studies (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL,
    source      TEXT NOT NULL,          -- file name the design came from
    file        TEXT NOT NULL,          -- the study file (TOML), as given
    seed        INTEGER NOT NULL,
    created_at  TEXT NOT NULL,
    created_by  INTEGER REFERENCES admins(id)
);

CREATE TABLE slots (
    id          INTEGER PRIMARY KEY,
    study_id    INTEGER NOT NULL REFERENCES studies(id),
    starts_at   REAL NOT NULL,          -- unix seconds
    ends_at     REAL NOT NULL,
    capacity    INTEGER NOT NULL,
    link_token  TEXT NOT NULL UNIQUE,   -- /join?slot=...
    created_at  TEXT NOT NULL
);

ALTER TABLE participants ADD COLUMN corral_study INTEGER REFERENCES studies(id);
ALTER TABLE participants ADD COLUMN slot_id INTEGER REFERENCES slots(id);
ALTER TABLE participants ADD COLUMN session_index INTEGER;  -- the study session (assignment) number
ALTER TABLE participants ADD COLUMN assignment TEXT;        -- JSON: AA condition, swap, block orders
ALTER TABLE participants ADD COLUMN block_index INTEGER NOT NULL DEFAULT 0;
ALTER TABLE participants ADD COLUMN partner_id INTEGER;
CREATE UNIQUE INDEX participants_session ON participants(corral_study, session_index) WHERE session_index IS NOT NULL;
