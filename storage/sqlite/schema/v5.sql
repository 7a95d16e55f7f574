-- hybridmap map store, schema version 5: access tokens and the audit trail (docs/security.md).
--
-- Migrates a version 4 database in place (inside the runner's one transaction, which also writes
-- meta.schema_version = 5). Only adds tables. Never edit this file once released.

-- One bearer token a client presents as `authorization: Bearer hm_<token_id>_<secret>`. Only the
-- SHA-256 of the secret is kept: the token itself is printed once, when it is made.
CREATE TABLE access_tokens (
  token_id      TEXT PRIMARY KEY NOT NULL,        -- public half: listed, revoked by it
  secret_sha256 BLOB NOT NULL CHECK (length(secret_sha256) = 32),
  role          TEXT NOT NULL CHECK (role IN ('robot', 'operator', 'admin')),
  robot_id      TEXT NOT NULL DEFAULT '',         -- role robot: the only robot id it may upload as
  maps          TEXT NOT NULL DEFAULT '',         -- map ids, comma-separated; '' = every map
  created_by    TEXT NOT NULL,                    -- the identity that made it
  created_ns    INTEGER NOT NULL,
  expires_ns    INTEGER NOT NULL DEFAULT 0 CHECK (expires_ns >= 0),   -- 0: never
  revoked_ns    INTEGER NOT NULL DEFAULT 0 CHECK (revoked_ns >= 0),   -- 0: not revoked
  last_used_ns  INTEGER NOT NULL DEFAULT 0 CHECK (last_used_ns >= 0)  -- 0: never used
) WITHOUT ROWID;

-- Every admin action and every refused call, oldest rows dropped beyond a bound (AppendAudit).
CREATE TABLE audit_log (
  id        INTEGER PRIMARY KEY AUTOINCREMENT,
  at_ns     INTEGER NOT NULL,
  principal TEXT NOT NULL,   -- token id ('bootstrap' for the configured admin token; '' none)
  method    TEXT NOT NULL,   -- full gRPC method, e.g. /hybridmap.v1.Admin/CreateMap
  target    TEXT NOT NULL,   -- map / robot / token the call was about, as given
  peer      TEXT NOT NULL,   -- the caller's address as gRPC reports it
  code      INTEGER NOT NULL,  -- gRPC status code of the answer (0: done)
  message   TEXT NOT NULL
);
CREATE INDEX audit_log_by_time ON audit_log(at_ns);
