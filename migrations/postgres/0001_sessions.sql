-- Sessions that outlive a process, shared by replicas (issue 41). One row per
-- session; its holder steps it under a lease it renews with every write.
-- Times are the database's own clock (`now()`), one clock for every replica.
CREATE TABLE sessions (
    id UUID PRIMARY KEY,
    -- The POST /sessions body as it came, the parser's seed, the model chosen
    -- (the body is emptied once the session has ended).
    body BYTEA NOT NULL,
    seed BIGINT NOT NULL,
    model TEXT,
    created_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    -- The replica that holds it (NULL: let go, to be taken up at once), how
    -- many times it has been taken (a write carries the epoch it holds: a
    -- stale holder's is refused), until when, and where the holder answers
    -- (its HTTP API, and its gRPC listener when it has one).
    holder TEXT,
    epoch BIGINT NOT NULL DEFAULT 1,
    lease_until TIMESTAMPTZ NOT NULL,
    address TEXT NOT NULL,
    grpc_address TEXT,
    -- Set when it ended: kept (without its journal) for its retention, so
    -- that any replica can send a reader to the one that keeps it readable.
    ended_at TIMESTAMPTZ
);
CREATE INDEX sessions_to_take ON sessions (lease_until) WHERE ended_at IS NULL;

-- The journal after the latest state: each step as taken, each command as
-- applied, numbered from 1 per session.
CREATE TABLE entries (
    session UUID NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    idx BIGINT NOT NULL,
    body BYTEA NOT NULL,
    PRIMARY KEY (session, idx)
);

-- The latest state of each session, after journal entry `after`.
CREATE TABLE states (
    session UUID PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
    after BIGINT NOT NULL,
    body BYTEA NOT NULL
);
