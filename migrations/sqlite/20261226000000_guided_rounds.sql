-- Transferability-guided campaigns ([transferability] in a campaign config): each round
-- of designs picked for the rig while the campaign runs, why each was picked, the bench
-- job that measured it, and the surrogate fitted after the round. Same columns and
-- meaning as migrations/postgres/20261226000000_guided_rounds.sql; see docs/schema.md.

CREATE TABLE guided_rounds (
    campaign_id       INTEGER NOT NULL REFERENCES campaigns (campaign_id),
    round             INTEGER NOT NULL CHECK (round >= 0),
    after_generation  INTEGER NOT NULL CHECK (after_generation >= 0),
    status            TEXT    NOT NULL DEFAULT 'picked' CHECK (status IN ('picked', 'fitted')),
    profile_id        INTEGER REFERENCES sim_profiles (profile_id),
    surrogate_json    TEXT    CHECK (surrogate_json IS NULL OR json_valid(surrogate_json)),
    predictions_json  TEXT    CHECK (predictions_json IS NULL OR json_valid(predictions_json)),
    loo_rmse_n        REAL,
    created_at        TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    fitted_at         TEXT,
    PRIMARY KEY (campaign_id, round),
    CHECK ((status = 'fitted') = (surrogate_json IS NOT NULL))
);

CREATE TABLE guided_picks (
    campaign_id           INTEGER NOT NULL,
    round                 INTEGER NOT NULL,
    pick                  INTEGER NOT NULL CHECK (pick >= 0),
    generation            INTEGER NOT NULL,
    idx                   INTEGER NOT NULL,
    label                 TEXT    NOT NULL,
    client_key            TEXT    NOT NULL,
    descriptor_json       TEXT    NOT NULL CHECK (json_valid(descriptor_json)),
    sim_lift_n            REAL    NOT NULL,
    predicted_real_lift_n REAL    NOT NULL,
    predicted_sd_n        REAL    NOT NULL,
    cost_h                REAL    NOT NULL,
    score                 REAL    NOT NULL,
    why                   TEXT    NOT NULL,
    status                TEXT    NOT NULL DEFAULT 'picked'
                          CHECK (status IN ('picked', 'submitted', 'measured', 'failed', 'cancelled', 'refused')),
    agent_id              TEXT,
    job_id                INTEGER,
    reason                TEXT,
    transfer_id           INTEGER REFERENCES transfers (transfer_id),
    real_lift_n           REAL,
    updated_at            TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    PRIMARY KEY (campaign_id, round, pick),
    FOREIGN KEY (campaign_id, round) REFERENCES guided_rounds (campaign_id, round),
    FOREIGN KEY (campaign_id, generation, idx) REFERENCES individuals (campaign_id, generation, idx),
    CHECK ((status = 'measured') = (real_lift_n IS NOT NULL))
);

-- One row per round: what was built, what it measured, and what the surrogate made of it.
CREATE VIEW guided_round_summary AS
SELECT r.campaign_id,
       r.round,
       r.after_generation,
       r.status,
       r.profile_id,
       COUNT(p.pick)                                          AS picks,
       SUM(CASE WHEN p.status = 'measured' THEN 1 ELSE 0 END) AS measured,
       SUM(CASE WHEN p.status IN ('failed', 'cancelled', 'refused') THEN 1 ELSE 0 END) AS not_measured,
       AVG(p.predicted_real_lift_n)                           AS mean_predicted_real_lift_n,
       AVG(p.real_lift_n)                                     AS mean_real_lift_n,
       MAX(p.real_lift_n)                                     AS best_real_lift_n,
       AVG(p.sim_lift_n)                                      AS mean_sim_lift_n,
       r.loo_rmse_n,
       r.fitted_at
FROM guided_rounds r
LEFT JOIN guided_picks p ON p.campaign_id = r.campaign_id AND p.round = r.round
GROUP BY r.campaign_id, r.round, r.after_generation, r.status, r.profile_id, r.loo_rmse_n, r.fitted_at;
