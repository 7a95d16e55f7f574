-- hybridmap map store, schema version 1.
--
-- Applied by the migration runner inside one transaction, which also writes
-- meta.schema_version = 1. Never edit a released migration: add v2.sql instead
-- (tiles with version ranges, map versions, registration results per scan).
-- Times are nanoseconds since the Unix epoch; poses are metres and unit quaternions.

CREATE TABLE meta (
  key   TEXT PRIMARY KEY NOT NULL,
  value TEXT NOT NULL
) WITHOUT ROWID;

CREATE TABLE maps (
  id          INTEGER PRIMARY KEY,
  name        TEXT NOT NULL UNIQUE,
  description TEXT NOT NULL DEFAULT '',
  created_ns  INTEGER NOT NULL
);

-- Robots are deployment-wide: one robot may upload to several maps.
CREATE TABLE robots (
  id         INTEGER PRIMARY KEY,
  name       TEXT NOT NULL UNIQUE,
  created_ns INTEGER NOT NULL
);

-- An upload session belongs to one map and is bound to one robot for good.
CREATE TABLE sessions (
  id         INTEGER PRIMARY KEY,
  map_id     INTEGER NOT NULL REFERENCES maps(id),
  robot_id   INTEGER NOT NULL REFERENCES robots(id),
  name       TEXT NOT NULL,
  created_ns INTEGER NOT NULL,
  UNIQUE (map_id, name),
  UNIQUE (id, map_id)  -- target of scans' composite key below
);
CREATE INDEX sessions_by_robot ON sessions(robot_id);

-- Raw scans exactly as uploaded. map_id is redundant with the session's map (the composite
-- foreign key keeps them equal) so that per-map queries and later per-map tables need no join.
CREATE TABLE scans (
  id                INTEGER PRIMARY KEY,
  map_id            INTEGER NOT NULL,
  session_id        INTEGER NOT NULL,
  seq               INTEGER NOT NULL CHECK (seq >= 0),
  stamp_ns          INTEGER NOT NULL,
  received_ns       INTEGER NOT NULL,
  sensor_kind       INTEGER NOT NULL,
  -- odometry pose map <- base
  odom_tx REAL NOT NULL, odom_ty REAL NOT NULL, odom_tz REAL NOT NULL,
  odom_qx REAL NOT NULL, odom_qy REAL NOT NULL, odom_qz REAL NOT NULL, odom_qw REAL NOT NULL,
  -- sensor extrinsic base <- sensor
  ext_tx REAL NOT NULL, ext_ty REAL NOT NULL, ext_tz REAL NOT NULL,
  ext_qx REAL NOT NULL, ext_qy REAL NOT NULL, ext_qz REAL NOT NULL, ext_qw REAL NOT NULL,
  codec             TEXT NOT NULL,
  codec_version     TEXT NOT NULL,
  point_count       INTEGER NOT NULL CHECK (point_count >= 0),
  quantization_bits INTEGER NOT NULL,
  has_intensity     INTEGER NOT NULL CHECK (has_intensity IN (0, 1)),
  payload_crc32     INTEGER NOT NULL CHECK (payload_crc32 BETWEEN 0 AND 4294967295),
  payload_bytes     INTEGER NOT NULL CHECK (payload_bytes = length(payload)),
  payload           BLOB NOT NULL,
  UNIQUE (session_id, seq),  -- idempotency key; also serves MAX(seq) and per-session listing
  FOREIGN KEY (session_id, map_id) REFERENCES sessions(id, map_id)
);
CREATE INDEX scans_by_map ON scans(map_id, id);
