-- Study-grade data. Migrations run on a connection with foreign keys off (store::open),
-- so that `trials` can be rebuilt to let `time_limit_s` be unknown, as it is for imports:
-- * rooms say what they were for (purpose) and which block of a study they ran;
-- * seats keep the participant who held them, for ever (the seat history);
-- * ids of rooms and trials come from one allocator in the file (`id_blocks`), shared by
--   every server and `corral import` writing to it;
-- * imports are recorded by the file's SHA-256, so importing a file twice is a no-op;
-- * ticks may carry the original recording's own `time`.

ALTER TABLE rooms ADD COLUMN purpose TEXT NOT NULL DEFAULT 'public'; -- public | admin | demo | study | demo-flow | imported
ALTER TABLE rooms ADD COLUMN block_index INTEGER;  -- index of the study block this room ran (participant rooms)
ALTER TABLE rooms ADD COLUMN block_name TEXT;
ALTER TABLE rooms ADD COLUMN block_kind TEXT;      -- practice | test
UPDATE rooms SET purpose = 'imported' WHERE kind = 'imported';
UPDATE rooms SET purpose = 'study' WHERE study_id IS NOT NULL;

ALTER TABLE seats ADD COLUMN participant_id INTEGER REFERENCES participants(id);

CREATE TABLE trials_new (
    id                  INTEGER PRIMARY KEY,
    room_id             INTEGER NOT NULL REFERENCES rooms(id),
    trial_index         INTEGER NOT NULL,
    condition_source    TEXT NOT NULL,
    condition_trial_id  INTEGER NOT NULL,
    seed                INTEGER NOT NULL,
    time_limit_s        REAL,              -- NULL: not known (imported recordings)
    agents              TEXT NOT NULL,
    params              TEXT NOT NULL,
    outcome             TEXT NOT NULL DEFAULT 'running',
    end_reason          TEXT,
    started_at          TEXT NOT NULL,
    ended_at            TEXT,
    duration_s          REAL,
    ticks               INTEGER
);
INSERT INTO trials_new SELECT id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents,
    params, outcome, end_reason, started_at, ended_at, duration_s, ticks FROM trials;
-- Imports before this version invented a time limit (rows x 0.02 s): not known.
UPDATE trials_new SET time_limit_s = NULL WHERE end_reason = 'imported';
DROP TABLE trials;
ALTER TABLE trials_new RENAME TO trials;
CREATE INDEX trials_room ON trials(room_id);

ALTER TABLE ticks ADD COLUMN time_s REAL;          -- the recording's own time (imports); NULL = tick x 0.02

CREATE TABLE id_blocks (
    name  TEXT PRIMARY KEY,                        -- rooms | trials
    next  INTEGER NOT NULL                         -- first id not yet handed out
);
INSERT INTO id_blocks (name, next) SELECT 'rooms', COALESCE(MAX(id), 0) + 1 FROM rooms;
INSERT INTO id_blocks (name, next) SELECT 'trials', COALESCE(MAX(id), 0) + 1 FROM trials;

CREATE TABLE imports (
    sha256      TEXT PRIMARY KEY,                  -- of the file's bytes
    file_name   TEXT NOT NULL,
    room_id     INTEGER,                           -- NULL: the file had no rows
    trial_id    INTEGER,
    rows        INTEGER NOT NULL,
    imported_at TEXT NOT NULL
);
