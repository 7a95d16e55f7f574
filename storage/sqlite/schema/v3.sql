-- hybridmap map store, schema version 3: per-map library models uploaded by operators, and the
-- state of the background hybrid pass.
--
-- Migrates a version 2 database in place (inside the runner's one transaction, which also writes
-- meta.schema_version = 3). Only adds tables. Never edit this file once released.

-- A model an operator added to one map's library (Admin.UploadModel). The mesh is kept as
-- uploaded (mesh_format 'ply'), validated before it is stored; vertices/triangles/size_* are
-- what the server read from it (size in the model frame, metres: width x, depth y, height z).
CREATE TABLE map_models (
  id            INTEGER PRIMARY KEY,
  map_id        INTEGER NOT NULL REFERENCES maps(id),
  model_id      TEXT NOT NULL CHECK (length(model_id) BETWEEN 1 AND 64),
  class_name    TEXT NOT NULL CHECK (length(class_name) BETWEEN 1 AND 64),
  mesh_format   TEXT NOT NULL CHECK (mesh_format IN ('ply')),
  vertices      INTEGER NOT NULL CHECK (vertices > 0),
  triangles     INTEGER NOT NULL CHECK (triangles > 0),
  size_x        REAL NOT NULL,
  size_y        REAL NOT NULL,
  size_z        REAL NOT NULL,
  uploaded_ns   INTEGER NOT NULL,
  mesh_bytes    INTEGER NOT NULL CHECK (mesh_bytes = length(mesh)),
  mesh          BLOB NOT NULL  -- last, so listings read without the overflow pages
);
CREATE UNIQUE INDEX map_models_by_id ON map_models(map_id, model_id);

-- The hybrid pass of a map: source_version is the map version whose points the newest hybrid
-- layers were computed from; pass_version the version the pass committed (0: nothing committed,
-- e.g. the points had not changed); complete_version the newest version whose hybrid layers cover
-- every point registered up to it (the pass's commit when nothing was registered while it ran,
-- or source_version when the pass found nothing to do). Written in the same transaction as the
-- pass's commit.
CREATE TABLE hybrid_state (
  map_id          INTEGER PRIMARY KEY REFERENCES maps(id),
  source_version  INTEGER NOT NULL CHECK (source_version >= 0),
  pass_version    INTEGER NOT NULL CHECK (pass_version >= 0),
  complete_version INTEGER NOT NULL CHECK (complete_version >= 0),
  passes          INTEGER NOT NULL CHECK (passes >= 0),
  updated_ns      INTEGER NOT NULL
);
