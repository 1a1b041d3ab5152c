-- What each mechanism of the emulated rig's own physics contributed to a measured
-- transfer's lift: the same build's mean lift with each mechanism switched off in turn
-- (N), and the actuator's achieved amplitude. NULL for a real rig and for the emulated
-- rig's quasi-steady reality. Same column and meaning as
-- migrations/sqlite/20261224010000_transfer_mechanisms.sql; see docs/schema.md.
ALTER TABLE transfers ADD COLUMN mechanisms_json JSONB;
