-- Transfers delivered by a bench-agent (TransferService.RecordTransfer): who measured
-- them, with what stroke, and the per-cycle detail. Same columns and meaning as
-- migrations/postgres/20261214000000_transfer_delivery.sql; see docs/schema.md.
--
-- A delivered transfer is keyed by (agent_id, agent_job_id): the unique index makes a
-- redelivery from the agent's outbox find the existing row instead of adding one.
-- Rows created through the store API without an agent keep both NULL (SQLite and
-- PostgreSQL both allow any number of NULL keys in a unique index).

ALTER TABLE transfers ADD COLUMN agent_id TEXT;
ALTER TABLE transfers ADD COLUMN agent_job_id INTEGER;
ALTER TABLE transfers ADD COLUMN label TEXT;
ALTER TABLE transfers ADD COLUMN stroke_json TEXT CHECK (stroke_json IS NULL OR json_valid(stroke_json));
ALTER TABLE transfers ADD COLUMN cycles INTEGER CHECK (cycles IS NULL OR cycles >= 1);
ALTER TABLE transfers ADD COLUMN per_cycle_lift_json TEXT
    CHECK (per_cycle_lift_json IS NULL OR json_valid(per_cycle_lift_json));
ALTER TABLE transfers ADD COLUMN drive_power_mean_w REAL;

CREATE UNIQUE INDEX transfers_by_agent_job ON transfers (agent_id, agent_job_id);
