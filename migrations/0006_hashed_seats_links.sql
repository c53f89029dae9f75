-- Seat tokens are no longer stored: a participant's seat token is derived by the server
-- (per process) and only its SHA-256 is kept. Plain tokens stored before are wiped.
ALTER TABLE participants ADD COLUMN seat_token_hash TEXT;
UPDATE participants SET seat_token = NULL;

-- More than one link to the same participant: a returning Prolific participant (same
-- PROLIFIC_PID) gets a new link, and the earlier ones (other tabs) keep working.
CREATE TABLE participant_links (
    token_hash      TEXT PRIMARY KEY,          -- SHA-256 of the link token
    participant_id  INTEGER NOT NULL REFERENCES participants(id),
    created_at      TEXT NOT NULL
);
CREATE INDEX participant_links_participant ON participant_links(participant_id);
CREATE INDEX participants_slot ON participants(slot_id);
