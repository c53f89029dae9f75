-- The study a room was opened for (participant rooms), so exports can select a study.
ALTER TABLE rooms ADD COLUMN study_id INTEGER REFERENCES studies(id);
CREATE INDEX rooms_study ON rooms(study_id);
