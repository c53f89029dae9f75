-- The tick log in compact chunks: one row per run of ticks of a trial (a writer batch, or
-- up to 250 ticks for imports and converted logs), the agents of every tick in one BLOB
-- (db/store/chunk.rs: fixed point at 1 mm, 0.001 rad and 1 mm/s, differences between
-- ticks as varints, deflated when smaller). Only db/store.rs reads or writes it.
-- The rows of the old `ticks` table are converted by the server when it opens the file
-- (db/store.rs `convert_tick_rows`, a trial per transaction), which then drops it.
CREATE TABLE tick_chunks (
    id          INTEGER PRIMARY KEY,
    trial_id    INTEGER NOT NULL REFERENCES trials(id),
    first_tick  INTEGER NOT NULL,
    last_tick   INTEGER NOT NULL,
    n_ticks     INTEGER NOT NULL,
    data        BLOB NOT NULL
);
CREATE UNIQUE INDEX tick_chunks_trial ON tick_chunks(trial_id, last_tick);
