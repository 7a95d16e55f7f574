-- hybridmap map store, schema version 4: a requested full rebuild of a map's hybrid layers
-- (Admin.RebuildHybrid).
--
-- Migrates a version 3 database in place (inside the runner's one transaction, which also writes
-- meta.schema_version = 4). Only adds a column. Never edit this file once released.

-- When an operator asked for the hybrid layers to be recomputed by one full pass (ns since the
-- epoch; 0: no request). The pass that answers clears it in the transaction of its commit (or of
-- its "covered" record), unless a newer request came in while it ran.
ALTER TABLE hybrid_state ADD COLUMN rebuild_requested_ns INTEGER NOT NULL DEFAULT 0
  CHECK (rebuild_requested_ns >= 0);
