-- Simulator profiles fitted by `flapfarm calibrate`: scale factors of the simulator
-- (wing::sim::profile) fitted to measured transfers, with their uncertainty, the
-- transfers they were fitted on and the leave-one-design-out table. A profile is never
-- changed once stored: a new fit under the same name is the next version. Same columns
-- and meaning as migrations/postgres/20261224230000_sim_profiles.sql; see docs/schema.md.

CREATE TABLE sim_profiles (
    profile_id               INTEGER PRIMARY KEY,
    name                     TEXT    NOT NULL CHECK (length(name) BETWEEN 1 AND 100),
    version                  INTEGER NOT NULL CHECK (version >= 1),
    base_sim_version         TEXT    NOT NULL,
    engine                   TEXT    NOT NULL,
    stroke_gain              REAL    NOT NULL,
    stroke_gain_sd           REAL    NOT NULL,
    aero_force_scale         REAL    NOT NULL,
    aero_force_scale_sd      REAL    NOT NULL,
    twist_stiffness_scale    REAL    NOT NULL,
    twist_stiffness_scale_sd REAL    NOT NULL,
    covariance_log_json      TEXT    NOT NULL CHECK (json_valid(covariance_log_json)),
    lift_sd_n                REAL    NOT NULL,
    rmse_unprofiled_n        REAL    NOT NULL,
    rmse_loo_n               REAL,
    transfers_json           TEXT    NOT NULL CHECK (json_valid(transfers_json)),
    loo_json                 TEXT    NOT NULL CHECK (json_valid(loo_json)),
    method                   TEXT    NOT NULL,
    created_at               TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    UNIQUE (name, version)
);

CREATE TRIGGER sim_profiles_no_update BEFORE UPDATE ON sim_profiles
BEGIN
    SELECT RAISE(ABORT, 'sim_profiles rows are immutable: store a new version');
END;
