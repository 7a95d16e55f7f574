-- hybridmap map store, schema version 6: sessions whose odometry frame is the robot's own
-- (ScanHeader.own_odom_frame): the server localises them in the map before it merges their scans.
--
-- Migrates a version 5 database in place (inside the runner's one transaction, which also writes
-- meta.schema_version = 6). Only adds a column. Never edit this file once released.

-- 1: the session's odometry poses are in the robot's own frame, whose place in the map is not
-- known; 0: they are map poses (the initial guesses as given). Fixed by the session's first scan.
ALTER TABLE sessions ADD COLUMN own_odom_frame INTEGER NOT NULL DEFAULT 0
  CHECK (own_odom_frame IN (0, 1));
