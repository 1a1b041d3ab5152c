-- Why a failed campaign failed: 'store' (the database failed it: unreachable past the
-- retry budget, full, a statement it refused), so it may be resumed once the database
-- is well; 'campaign' (its config, engine or evaluator), which would fail again.
-- NULL unless the status is 'failed'. The reason's text is the campaign.failed event's.
ALTER TABLE campaigns ADD COLUMN failure_kind TEXT
    CHECK (failure_kind IN ('store', 'campaign'));
