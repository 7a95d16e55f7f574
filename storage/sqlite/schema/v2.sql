-- hybridmap map store, schema version 2: map versions, versioned tiles, registration results.
--
-- Migrates a version 1 database in place (inside the runner's one transaction, which also writes
-- meta.schema_version = 2). Nothing of version 1 is rewritten: maps gain columns with defaults,
-- scans gain a unique index, and the new tables start empty. Never edit this file once released.
-- Times are nanoseconds since the Unix epoch; poses are metres and unit quaternions (x y z w).

-- Per-map options, read by the mapping worker. history_keep_versions = 0 keeps every version;
-- N > 0 keeps the last N (older ones are folded at each commit). oldest_version is the oldest
-- version that can still be read (raised by compaction; 0 = nothing folded yet).
ALTER TABLE maps ADD COLUMN registration_method TEXT NOT NULL DEFAULT 'ndt';
ALTER TABLE maps ADD COLUMN tile_edge_m REAL NOT NULL DEFAULT 8.0 CHECK (tile_edge_m > 0);
ALTER TABLE maps ADD COLUMN voxel_leaf_m REAL NOT NULL DEFAULT 0.02 CHECK (voxel_leaf_m > 0);
ALTER TABLE maps ADD COLUMN history_keep_versions INTEGER NOT NULL DEFAULT 0
  CHECK (history_keep_versions >= 0);
ALTER TABLE maps ADD COLUMN oldest_version INTEGER NOT NULL DEFAULT 0 CHECK (oldest_version >= 0);

-- Target of the composite (scan, map) foreign keys below: a registration or a version can only
-- name a scan of its own map.
CREATE UNIQUE INDEX scans_id_map ON scans(id, map_id);

-- One row per committed version. Version 0 (the empty map) has no row; commit v = latest + 1.
-- Rows below maps.oldest_version are deleted by compaction.
CREATE TABLE map_versions (
  map_id        INTEGER NOT NULL REFERENCES maps(id),
  version       INTEGER NOT NULL CHECK (version >= 1),
  cause         TEXT NOT NULL,             -- e.g. 'scan 17 registered'
  created_ns    INTEGER NOT NULL,
  scan_id       INTEGER,                   -- the scan that caused it, if any
  tiles_put     INTEGER NOT NULL CHECK (tiles_put >= 0),
  tiles_removed INTEGER NOT NULL CHECK (tiles_removed >= 0),
  PRIMARY KEY (map_id, version),
  FOREIGN KEY (scan_id, map_id) REFERENCES scans(id, map_id)
) WITHOUT ROWID;

-- Copy-on-write tiles. A row is valid from the version that wrote it (valid_from) until the
-- version that replaced or removed its tile (valid_to, NULL while current); rows are never
-- updated except to set valid_to once. A tile at a version is all its rows visible there, one per
-- part (0..n-1, written together). Visible at v: valid_from <= v AND (valid_to IS NULL OR
-- valid_to > v). content_hash is FNV-1a 64 of the tile's parts' payloads concatenated in part
-- order (the same on every part row), stored as the two's-complement INTEGER of the uint64.
-- layer is core::Layer, lod the level of detail; (ix, iy, iz) the tile indices.
CREATE TABLE tiles (
  id            INTEGER PRIMARY KEY,
  map_id        INTEGER NOT NULL REFERENCES maps(id),
  layer         INTEGER NOT NULL CHECK (layer BETWEEN 0 AND 255),
  lod           INTEGER NOT NULL CHECK (lod >= 0),
  ix            INTEGER NOT NULL,
  iy            INTEGER NOT NULL,
  iz            INTEGER NOT NULL,
  part          INTEGER NOT NULL CHECK (part >= 0),
  valid_from    INTEGER NOT NULL CHECK (valid_from >= 1),
  valid_to      INTEGER CHECK (valid_to IS NULL OR valid_to > valid_from),
  codec         TEXT NOT NULL,
  codec_version TEXT NOT NULL,
  point_count   INTEGER NOT NULL CHECK (point_count >= 0),
  content_hash  INTEGER NOT NULL,
  payload_bytes INTEGER NOT NULL CHECK (payload_bytes = length(payload)),
  payload       BLOB NOT NULL  -- last, so header columns are read without the overflow pages
);
-- History of one tile, and bbox (ix range) reads at any version.
CREATE UNIQUE INDEX tiles_by_key ON tiles(map_id, layer, lod, ix, iy, iz, part, valid_from);
-- At most one current row per tile part; serves closing rows, reads at the latest version and
-- loading the current map.
CREATE UNIQUE INDEX tiles_current ON tiles(map_id, layer, lod, ix, iy, iz, part)
  WHERE valid_to IS NULL;
-- Compaction (rows closed at or before a version) and "what changed in v".
CREATE INDEX tiles_closed ON tiles(map_id, valid_to) WHERE valid_to IS NOT NULL;
CREATE INDEX tiles_by_valid_from ON tiles(map_id, valid_from);

-- The registration result of a scan; a scan without a row is pending. version is the map version
-- that contains the scan (the commit that recorded this result).
CREATE TABLE scan_registrations (
  scan_id       INTEGER PRIMARY KEY,
  map_id        INTEGER NOT NULL REFERENCES maps(id),
  status        TEXT NOT NULL CHECK (status IN ('registered', 'unregistered', 'pending')),
  reason        TEXT NOT NULL,
  -- initial guess map <- base (odometry composed as the worker did)
  guess_tx REAL NOT NULL, guess_ty REAL NOT NULL, guess_tz REAL NOT NULL,
  guess_qx REAL NOT NULL, guess_qy REAL NOT NULL, guess_qz REAL NOT NULL, guess_qw REAL NOT NULL,
  -- corrected pose map <- base (the guess when unregistered)
  corr_tx REAL NOT NULL, corr_ty REAL NOT NULL, corr_tz REAL NOT NULL,
  corr_qx REAL NOT NULL, corr_qy REAL NOT NULL, corr_qz REAL NOT NULL, corr_qw REAL NOT NULL,
  fitness       REAL NOT NULL,
  iterations    INTEGER NOT NULL CHECK (iterations >= 0),
  version       INTEGER NOT NULL CHECK (version >= 1),
  registered_ns INTEGER NOT NULL,
  FOREIGN KEY (scan_id, map_id) REFERENCES scans(id, map_id)
);
CREATE INDEX scan_registrations_by_map ON scan_registrations(map_id, status);
CREATE INDEX scan_registrations_by_version ON scan_registrations(map_id, version);
