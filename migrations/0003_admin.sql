-- Lab admin accounts, their sessions, and the audit log of admin actions.
CREATE TABLE admins (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL UNIQUE,
    password_hash TEXT NOT NULL,              -- argon2id, PHC string
    created_at    TEXT NOT NULL
);

CREATE TABLE admin_sessions (
    token_hash  TEXT PRIMARY KEY,             -- SHA-256 of the session cookie
    admin_id    INTEGER NOT NULL REFERENCES admins(id),
    csrf        TEXT NOT NULL,                -- must come back in X-CSRF-Token on every change
    created_at  TEXT NOT NULL,
    expires_at  REAL NOT NULL                 -- unix seconds
);

CREATE TABLE audit_log (
    id        INTEGER PRIMARY KEY,
    admin_id  INTEGER,
    at        TEXT NOT NULL,
    action    TEXT NOT NULL,
    detail    TEXT NOT NULL                   -- JSON
);
