-- Campaigns derived from another: an extension (more generations of a finished
-- campaign) or a fork (a new campaign seeded from one of another's generations). The
-- derived campaign holds copies of its parent's generations 0..=parent_generation
-- (individuals, evaluations, fronts, the engine state at parent_generation), so every
-- view reads it as a campaign of its own; this row says where they came from.
CREATE TABLE campaign_lineage (
    campaign_id        INTEGER PRIMARY KEY REFERENCES campaigns (campaign_id),
    parent_campaign_id INTEGER NOT NULL REFERENCES campaigns (campaign_id),
    parent_generation  INTEGER NOT NULL CHECK (parent_generation >= 0),
    kind               TEXT    NOT NULL CHECK (kind IN ('extend', 'fork')),
    CHECK (campaign_id <> parent_campaign_id)
);
CREATE INDEX campaign_lineage_by_parent ON campaign_lineage (parent_campaign_id);
