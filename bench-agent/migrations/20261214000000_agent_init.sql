-- The bench-agent's own state (an SQLite file, `state_db` in its config): the job queue,
-- measured results, the outbox towards the coordinator, and every job's history.
-- Times are integer milliseconds since the Unix epoch (`*_unix_ms`); units are in
-- column names (_n newtons, _w watts, _m metres); booleans are 0/1. See docs/bench-agent.md.

CREATE TABLE jobs (
    job_id          INTEGER PRIMARY KEY,
    -- Idempotency key of SubmitJob; NULL when none was given.
    client_key      TEXT UNIQUE,
    state           TEXT    NOT NULL CHECK (state IN ('queued', 'awaiting_build',
                    'awaiting_mount', 'running', 'measured', 'reported', 'failed',
                    'cancelled', 'interrupted')),
    reason          TEXT,
    campaign_id     INTEGER,
    generation      INTEGER CHECK (generation IS NULL OR generation >= 0),
    idx             INTEGER CHECK (idx IS NULL OR idx >= 0),
    label           TEXT    NOT NULL,
    wing_json       TEXT    NOT NULL CHECK (json_valid(wing_json)),
    -- The wing crate's Stroke, JSON (radians).
    stroke_json     TEXT    NOT NULL CHECK (json_valid(stroke_json)),
    cycles          INTEGER NOT NULL CHECK (cycles >= 1),
    sim_lift_n      REAL    NOT NULL,
    sim_lift_source TEXT    NOT NULL CHECK (sim_lift_source IN ('campaign', 'given', 'simulated')),
    c_ms            REAL    NOT NULL,
    mounted         INTEGER NOT NULL DEFAULT 0 CHECK (mounted IN (0, 1)),
    created_unix_ms INTEGER NOT NULL,
    updated_unix_ms INTEGER NOT NULL,
    CHECK ((campaign_id IS NULL) = (generation IS NULL) AND (generation IS NULL) = (idx IS NULL))
);
CREATE INDEX jobs_by_state ON jobs (state, job_id);

-- One measured result per job, written in the same transaction as the MEASURED state.
CREATE TABLE results (
    job_id              INTEGER PRIMARY KEY REFERENCES jobs (job_id),
    lift_mean_n         REAL    NOT NULL,
    lift_sd_n           REAL    NOT NULL,
    per_cycle_lift_json TEXT    NOT NULL CHECK (json_valid(per_cycle_lift_json)),
    drive_power_mean_w  REAL,
    cycles              INTEGER NOT NULL CHECK (cycles >= 1),
    -- Tare bias [Fx, Fy, Fz (N), Tx, Ty, Tz (N·m)], JSON.
    bias_ft_json        TEXT    NOT NULL CHECK (json_valid(bias_ft_json)),
    artefact_path       TEXT    NOT NULL,
    artefact_sha256     TEXT    NOT NULL,
    artefact_bytes      INTEGER NOT NULL CHECK (artefact_bytes >= 0),
    emulated            INTEGER NOT NULL CHECK (emulated IN (0, 1)),
    rig                 TEXT    NOT NULL,
    measured_unix_ms    INTEGER NOT NULL
);

-- Results to deliver to the coordinator (TransferService.RecordTransfer); a row is
-- delivered once the coordinator acknowledged it (transfer_id set).
CREATE TABLE outbox (
    job_id               INTEGER PRIMARY KEY REFERENCES results (job_id),
    attempts             INTEGER NOT NULL DEFAULT 0 CHECK (attempts >= 0),
    next_attempt_unix_ms INTEGER NOT NULL,
    last_error           TEXT,
    delivered_unix_ms    INTEGER,
    transfer_id          INTEGER,
    CHECK ((delivered_unix_ms IS NULL) = (transfer_id IS NULL))
);
CREATE INDEX outbox_pending ON outbox (next_attempt_unix_ms) WHERE delivered_unix_ms IS NULL;

-- Every state change and operator step, append-only.
CREATE TABLE job_events (
    event_id   INTEGER PRIMARY KEY,
    job_id     INTEGER NOT NULL REFERENCES jobs (job_id),
    at_unix_ms INTEGER NOT NULL,
    state      TEXT    NOT NULL,
    kind       TEXT    NOT NULL,
    actor      TEXT    NOT NULL,
    detail     TEXT    NOT NULL DEFAULT ''
);
CREATE INDEX job_events_by_job ON job_events (job_id, event_id);

CREATE TRIGGER job_events_no_update BEFORE UPDATE ON job_events
BEGIN
    SELECT RAISE(ABORT, 'job events are append-only');
END;
CREATE TRIGGER job_events_no_delete BEFORE DELETE ON job_events
BEGIN
    SELECT RAISE(ABORT, 'job events are append-only');
END;
