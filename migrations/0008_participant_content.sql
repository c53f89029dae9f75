-- The participant's language (one of their study's) and when their session ended;
-- `outcome` now names every ending: completed | declined | no_partner | partner_lost |
-- disconnected | interrupted.
ALTER TABLE participants ADD COLUMN language TEXT;
ALTER TABLE participants ADD COLUMN ended_at TEXT;
