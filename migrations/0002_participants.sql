-- Participants and where each is in the flow: entry, consent, demographics,
-- instructions, controls check, practice, lobby, trials, debrief, done.
CREATE TABLE participants (
    id              INTEGER PRIMARY KEY,
    token_hash      TEXT NOT NULL UNIQUE,      -- SHA-256 of the participant's link token
    flow            TEXT NOT NULL,             -- which flow (study design) they follow
    entry           TEXT NOT NULL,             -- link | prolific
    prolific_pid    TEXT,
    study_id        TEXT,
    session_id      TEXT,
    step            TEXT NOT NULL,
    consent_at      TEXT,
    demographics    TEXT,                      -- JSON: age, gender, handedness, gaming
    controls_ok_at  TEXT,
    room_id         INTEGER,                   -- the room of the current practice or trials
    seat_token      TEXT,                      -- the seat in it (handed back on reload)
    lobby_since     REAL,                      -- unix seconds
    last_seen       REAL,                      -- unix seconds
    outcome         TEXT,                      -- completed | no_partner | interrupted
    completion_code TEXT,
    comments        TEXT,
    created_at      TEXT NOT NULL,
    updated_at      TEXT NOT NULL
);
CREATE UNIQUE INDEX participants_prolific ON participants(flow, prolific_pid, study_id) WHERE prolific_pid IS NOT NULL;
CREATE INDEX participants_step ON participants(flow, step);
