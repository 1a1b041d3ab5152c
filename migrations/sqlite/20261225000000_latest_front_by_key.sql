-- `latest_front` with the same columns and rows as before, its newest generation found
-- by one primary-key probe per campaign (the key of `fronts` starts with campaign_id,
-- generation), driven from `campaigns`: a MAX(generation) ... GROUP BY over `fronts`
-- reads every front row ever stored (1,000,000 for one 1,000 x 1,000 campaign) to show
-- one campaign's front. Same view as migrations/postgres/20261225000000_latest_front_by_key.sql.
DROP VIEW latest_front;
CREATE VIEW latest_front AS
SELECT c.campaign_id,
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
FROM campaigns c
JOIN fronts f
  ON f.campaign_id = c.campaign_id
 AND f.generation = (SELECT MAX(f2.generation) FROM fronts f2 WHERE f2.campaign_id = c.campaign_id)
JOIN individuals i
  ON i.campaign_id = f.campaign_id AND i.generation = f.member_generation AND i.idx = f.member_idx
LEFT JOIN evaluations e
  ON e.campaign_id = f.campaign_id AND e.generation = f.member_generation AND e.idx = f.member_idx;
