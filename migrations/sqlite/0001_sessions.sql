-- Sessions that outlive the process (issue 41). One row per live session;
-- a session that ends is deleted with its journal.
CREATE TABLE sessions (
    id TEXT PRIMARY KEY,
    -- The POST /sessions body as it came, the parser's seed, the model chosen.
    body BLOB NOT NULL,
    seed INTEGER NOT NULL,
    model TEXT,
    created_at INTEGER NOT NULL
);

-- The journal after the latest state: each step as taken, each command as
-- applied, numbered from 1 per session.
CREATE TABLE entries (
    session TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    body BLOB NOT NULL,
    PRIMARY KEY (session, idx)
) WITHOUT ROWID;

-- The latest state of each session, after journal entry `after`.
CREATE TABLE states (
    session TEXT PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
    after INTEGER NOT NULL,
    body BLOB NOT NULL
);
