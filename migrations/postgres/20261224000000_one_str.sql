-- One STR everywhere: L_max is the largest simulated lift of every measured design of
-- an analysis, hand designs included (the paper's definition of STR), not of the
-- campaign's transfers alone. A campaign's rows are normalised by the largest L_S of its
-- measured transfers and of every measured hand-design transfer (hand designs are the
-- references measured beside every campaign); a hand design's rows, which belong to no
-- campaign, by the largest L_S of every measured transfer. Same columns as before; see
-- docs/schema.md. Same text as migrations/sqlite/20261224000000_one_str.sql.

DROP VIEW transfer_gap;

CREATE VIEW transfer_gap AS
WITH measured AS (
    SELECT campaign_id, sim_lift_mean_n FROM transfers WHERE lift_mean_n IS NOT NULL
),
hand AS (
    SELECT MAX(sim_lift_mean_n) AS l FROM measured WHERE campaign_id IS NULL
),
per_campaign AS (
    SELECT campaign_id, MAX(sim_lift_mean_n) AS l
    FROM measured WHERE campaign_id IS NOT NULL GROUP BY campaign_id
),
overall AS (
    SELECT MAX(sim_lift_mean_n) AS l FROM measured
),
normalised AS (
    SELECT t.*,
           CASE
               WHEN t.campaign_id IS NULL THEN o.l
               WHEN h.l IS NULL THEN c.l
               WHEN c.l IS NULL THEN h.l
               WHEN c.l >= h.l THEN c.l
               ELSE h.l
           END AS l_max
    FROM transfers t
    CROSS JOIN hand h
    CROSS JOIN overall o
    LEFT JOIN per_campaign c ON c.campaign_id = t.campaign_id
)
SELECT transfer_id,
       campaign_id,
       generation,
       idx,
       rig,
       status,
       emulated,
       sim_lift_mean_n AS l_s_n,
       lift_mean_n AS l_r_n,
       lift_sd_n AS l_r_sd_n,
       l_max AS l_max_n,
       (lift_mean_n - sim_lift_mean_n) / NULLIF(l_max, 0) AS str,
       c_ms,
       measured_at
FROM normalised;
