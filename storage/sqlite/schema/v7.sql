-- hybridmap map store, schema version 7: what an upload session is and who opened it, so that a
-- new recording uploaded under an old session's name is refused instead of taken for its
-- resumption, and a session opened by one token takes no scans of another.
--
-- Migrates a version 6 database in place (inside the runner's one transaction, which also writes
-- meta.schema_version = 7). Only adds columns. Never edit this file once released.

-- hybridmap.v1.ScanHeader.session_fingerprint of the session's first scan; '' for none (every
-- session stored before version 7).
ALTER TABLE sessions ADD COLUMN fingerprint TEXT NOT NULL DEFAULT '';
-- The token id that stored the session's first scan with authentication on; '' with it off (and
-- for every session stored before version 7): then any token may continue it.
ALTER TABLE sessions ADD COLUMN owner TEXT NOT NULL DEFAULT '';
