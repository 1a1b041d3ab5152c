-- Verification by recomputation (docs/security.md, "Results earn trust").
--
-- evaluations.trust: 'unverified' (one worker's word), 'verified' (a second, independent
-- computation gave the same bits), 'invalidated' (its worker was caught lying; the row is
-- never reused and is recomputed by the coordinator). Rows stored before this migration
-- are unverified.
ALTER TABLE evaluations ADD COLUMN trust TEXT NOT NULL DEFAULT 'unverified'
    CHECK (trust IN ('unverified', 'verified', 'invalidated'));
CREATE INDEX evaluations_by_worker_trust ON evaluations (worker_id, trust);

-- Workers whose result differed from an independent recomputation: never leased to
-- again, whatever name or token they come back with under this worker id.
CREATE TABLE worker_quarantines (
    worker_id      INTEGER PRIMARY KEY REFERENCES workers (worker_id),
    quarantined_at TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    campaign_id    INTEGER NOT NULL,
    generation     INTEGER NOT NULL,
    idx            INTEGER NOT NULL,
    reason         TEXT    NOT NULL,
    invalidated    INTEGER NOT NULL CHECK (invalidated >= 0)
);

-- Every evaluation row replaced by a recomputation, as it was before: the audit trail of
-- what a quarantined worker had claimed.
CREATE TABLE evaluation_revisions (
    campaign_id  INTEGER NOT NULL,
    generation   INTEGER NOT NULL,
    idx          INTEGER NOT NULL,
    revised_at   TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    worker_id    INTEGER,
    changed      INTEGER NOT NULL CHECK (changed IN (0, 1)),
    before_json  TEXT    NOT NULL CHECK (json_valid(before_json)),
    PRIMARY KEY (campaign_id, generation, idx, revised_at)
);
