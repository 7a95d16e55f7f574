-- hybridmap map store on PostgreSQL, schema version 2: the SQLite schema's version 7 (what an
-- upload session is, storage/sqlite/schema/v7.sql, and who opened it). Applied by the migration
-- runner inside one transaction, which also writes meta.schema_version = 2. Only adds columns.
-- Never edit a released migration: add v3.sql instead.

ALTER TABLE sessions ADD COLUMN fingerprint text NOT NULL DEFAULT '';
ALTER TABLE sessions ADD COLUMN owner text NOT NULL DEFAULT '';
