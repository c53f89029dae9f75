-- What the log holds of each trial: its tick rows, first and last tick. Kept by every tick
-- write in the same transaction as the rows (db/store.rs `insert_ticks`: the writer and
-- `corral import`), so room health and crash recovery read one row per trial instead of
-- counting the trial's ticks. Filled once here from the ticks already logged.
CREATE TABLE trial_log (
    trial_id    INTEGER PRIMARY KEY REFERENCES trials(id),
    tick_rows   INTEGER NOT NULL,
    min_tick    INTEGER NOT NULL,
    max_tick    INTEGER NOT NULL
);

INSERT INTO trial_log (trial_id, tick_rows, min_tick, max_tick)
    SELECT trial_id, COUNT(*), MIN(tick), MAX(tick) FROM ticks GROUP BY trial_id;
