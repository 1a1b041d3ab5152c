-- The emulated rig's per-mechanism breakdown of a measured result (JSON of
-- MechanismBreakdown, N and rad); NULL for a real rig.
ALTER TABLE results ADD COLUMN mechanisms_json TEXT
    CHECK (mechanisms_json IS NULL OR json_valid(mechanisms_json));
