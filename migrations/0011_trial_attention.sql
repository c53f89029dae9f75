-- What each participant's page measured of their attention during a trial (protocol 2.1
-- `attention`, sent once after the trial's end; core/attention.rs checks it), and the
-- study's thresholds it went over (`flags`: comma-separated names, '' for none).
CREATE TABLE trial_attention (
    trial_id            INTEGER NOT NULL REFERENCES trials(id),
    herder              INTEGER NOT NULL,
    observed_s          REAL NOT NULL,
    hidden_s            REAL NOT NULL,
    hidden_count        INTEGER NOT NULL,
    blur_s              REAL NOT NULL,
    blur_count          INTEGER NOT NULL,
    pointer_lock_lost   INTEGER NOT NULL,
    longest_idle_s      REAL NOT NULL,
    frames              INTEGER NOT NULL,
    fps_median          REAL NOT NULL,
    fps_p5              REAL NOT NULL,
    longest_frame_ms    REAL NOT NULL,
    keyboard_layout     TEXT NOT NULL,
    flags               TEXT NOT NULL,
    received_at         TEXT NOT NULL,
    PRIMARY KEY (trial_id, herder)
);
