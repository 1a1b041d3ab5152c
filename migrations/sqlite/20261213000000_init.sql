-- flapfarm store, SQLite flavour. Same tables, columns and meaning as
-- migrations/postgres/20261213000000_init.sql; see docs/schema.md.
-- Conventions: times are ISO-8601 UTC text ('2026-12-13T03:30:00.123Z'); JSON columns
-- end in `_json` and hold JSON text; units are in column names (_n newtons, _w watts,
-- _nm newton-metres, _rad radians, _m metres, _ms milliseconds); booleans are 0/1.

CREATE TABLE campaigns (
    campaign_id  INTEGER PRIMARY KEY,
    name         TEXT    NOT NULL,
    config_toml  TEXT    NOT NULL,
    config_json  TEXT    NOT NULL CHECK (json_valid(config_json)),
    seed         INTEGER NOT NULL CHECK (seed >= 0),
    sim_version  TEXT    NOT NULL,
    status       TEXT    NOT NULL DEFAULT 'pending'
                 CHECK (status IN ('pending', 'running', 'paused', 'completed', 'failed', 'cancelled')),
    created_at   TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at   TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at  TEXT
);

CREATE TABLE generations (
    campaign_id       INTEGER NOT NULL REFERENCES campaigns (campaign_id),
    generation        INTEGER NOT NULL CHECK (generation >= 0),
    population_size   INTEGER NOT NULL CHECK (population_size >= 0),
    evaluated_count   INTEGER NOT NULL DEFAULT 0,
    failed_count      INTEGER NOT NULL DEFAULT 0,
    front_size        INTEGER,
    hypervolume       REAL,
    igd               REAL,
    engine_state_json TEXT CHECK (engine_state_json IS NULL OR json_valid(engine_state_json)),
    started_at        TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    completed_at      TEXT,
    PRIMARY KEY (campaign_id, generation)
);

CREATE TABLE individuals (
    campaign_id   INTEGER NOT NULL,
    generation    INTEGER NOT NULL,
    idx           INTEGER NOT NULL CHECK (idx >= 0),
    genotype_json TEXT    NOT NULL CHECK (json_valid(genotype_json)),
    genotype_hash TEXT    NOT NULL,
    wing_json     TEXT CHECK (wing_json IS NULL OR json_valid(wing_json)),
    blades        INTEGER CHECK (blades IS NULL OR blades >= 1),
    span_m        REAL,
    c_ms          REAL,
    PRIMARY KEY (campaign_id, generation, idx),
    FOREIGN KEY (campaign_id, generation) REFERENCES generations (campaign_id, generation)
);
CREATE INDEX individuals_by_genotype_hash ON individuals (genotype_hash);

CREATE TABLE workers (
    worker_id         INTEGER PRIMARY KEY,
    name              TEXT    NOT NULL UNIQUE,
    host              TEXT    NOT NULL,
    sim_version       TEXT    NOT NULL,
    protocol_version  INTEGER NOT NULL,
    threads           INTEGER NOT NULL CHECK (threads >= 1),
    registered_at     TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    last_heartbeat_at TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE evaluations (
    campaign_id      INTEGER NOT NULL,
    generation       INTEGER NOT NULL,
    idx              INTEGER NOT NULL,
    status           TEXT    NOT NULL CHECK (status IN ('ok', 'failed')),
    error            TEXT,
    objectives_json  TEXT CHECK (objectives_json IS NULL OR json_valid(objectives_json)),
    lift_mean_n      REAL,
    lift_cycle_sd_n  REAL,
    power_mean_w     REAL,
    peak_torque_nm   REAL,
    peak_twist_rad   REAL,
    diagnostics_json TEXT CHECK (diagnostics_json IS NULL OR json_valid(diagnostics_json)),
    worker_id        INTEGER REFERENCES workers (worker_id),
    attempt          INTEGER NOT NULL CHECK (attempt >= 1),
    wall_time_ms     REAL    NOT NULL CHECK (wall_time_ms >= 0),
    sim_version      TEXT    NOT NULL,
    evaluated_at     TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    PRIMARY KEY (campaign_id, generation, idx),
    FOREIGN KEY (campaign_id, generation, idx) REFERENCES individuals (campaign_id, generation, idx),
    CHECK ((status = 'ok' AND error IS NULL AND objectives_json IS NOT NULL)
        OR (status = 'failed' AND error IS NOT NULL))
);
CREATE INDEX evaluations_by_sim_version ON evaluations (sim_version, status);

CREATE TABLE fronts (
    campaign_id       INTEGER NOT NULL,
    generation        INTEGER NOT NULL,
    member_generation INTEGER NOT NULL,
    member_idx        INTEGER NOT NULL,
    PRIMARY KEY (campaign_id, generation, member_generation, member_idx),
    FOREIGN KEY (campaign_id, generation) REFERENCES generations (campaign_id, generation),
    FOREIGN KEY (campaign_id, member_generation, member_idx)
        REFERENCES individuals (campaign_id, generation, idx),
    CHECK (member_generation <= generation)
);

CREATE TABLE transfers (
    transfer_id      INTEGER PRIMARY KEY,
    campaign_id      INTEGER REFERENCES campaigns (campaign_id),
    generation       INTEGER,
    idx              INTEGER,
    design_wing_json TEXT    NOT NULL CHECK (json_valid(design_wing_json)),
    sim_lift_mean_n  REAL    NOT NULL,
    c_ms             REAL,
    rig              TEXT    NOT NULL,
    status           TEXT    NOT NULL DEFAULT 'queued'
                     CHECK (status IN ('queued', 'awaiting_operator', 'running', 'measured', 'failed', 'cancelled')),
    steps_json       TEXT    NOT NULL DEFAULT '[]' CHECK (json_valid(steps_json)),
    lift_mean_n      REAL,
    lift_sd_n        REAL,
    artefact_path    TEXT,
    artefact_sha256  TEXT,
    emulated         INTEGER CHECK (emulated IN (0, 1)),
    reason           TEXT,
    created_at       TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at       TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    measured_at      TEXT,
    FOREIGN KEY (campaign_id, generation, idx) REFERENCES individuals (campaign_id, generation, idx),
    CHECK ((generation IS NULL) = (idx IS NULL)),
    CHECK (generation IS NULL OR campaign_id IS NOT NULL)
);

CREATE TABLE events (
    event_id    INTEGER PRIMARY KEY,
    at          TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    campaign_id INTEGER REFERENCES campaigns (campaign_id),
    actor       TEXT    NOT NULL,
    kind        TEXT    NOT NULL,
    detail_json TEXT    NOT NULL DEFAULT '{}' CHECK (json_valid(detail_json))
);
CREATE INDEX events_by_campaign ON events (campaign_id, event_id);

CREATE TRIGGER events_no_update BEFORE UPDATE ON events
BEGIN
    SELECT RAISE(ABORT, 'events are append-only');
END;
CREATE TRIGGER events_no_delete BEFORE DELETE ON events
BEGIN
    SELECT RAISE(ABORT, 'events are append-only');
END;

-- Views for users: see docs/schema.md.

CREATE VIEW latest_front AS
SELECT f.campaign_id,
       f.generation,
       f.member_generation,
       f.member_idx,
       i.genotype_hash,
       e.objectives_json,
       e.lift_mean_n,
       e.power_mean_w,
       e.peak_torque_nm,
       i.blades,
       i.span_m,
       i.c_ms
FROM fronts f
JOIN (SELECT campaign_id, MAX(generation) AS generation FROM fronts GROUP BY campaign_id) newest
  ON newest.campaign_id = f.campaign_id AND newest.generation = f.generation
JOIN individuals i
  ON i.campaign_id = f.campaign_id AND i.generation = f.member_generation AND i.idx = f.member_idx
LEFT JOIN evaluations e
  ON e.campaign_id = f.campaign_id AND e.generation = f.member_generation AND e.idx = f.member_idx;

CREATE VIEW hypervolume_by_generation AS
SELECT g.campaign_id,
       c.name AS campaign_name,
       g.generation,
       g.hypervolume,
       g.igd,
       g.front_size,
       g.evaluated_count,
       g.failed_count,
       g.completed_at
FROM generations g
JOIN campaigns c ON c.campaign_id = g.campaign_id
WHERE g.completed_at IS NOT NULL;

CREATE VIEW transfer_gap AS
SELECT t.transfer_id,
       t.campaign_id,
       t.generation,
       t.idx,
       t.rig,
       t.status,
       t.emulated,
       t.sim_lift_mean_n AS l_s_n,
       t.lift_mean_n AS l_r_n,
       t.lift_sd_n AS l_r_sd_n,
       MAX(t.sim_lift_mean_n) OVER (PARTITION BY t.campaign_id) AS l_max_n,
       (t.lift_mean_n - t.sim_lift_mean_n)
           / NULLIF(MAX(t.sim_lift_mean_n) OVER (PARTITION BY t.campaign_id), 0) AS str,
       t.c_ms,
       t.measured_at
FROM transfers t;
