//! The transfers page: a campaign's transfers (with the hand designs measured beside
//! it) with L_S, L_R, STR and the emulated flag, Table II, and the gap analysis (the
//! fit of STR against C_MS, its bootstrap band, the neighbour region) — the analysis
//! crate's own numbers, the ones `flapfarm report` writes.

use axum::Json;
use axum::extract::{Query, State};
use serde::Deserialize;
use store::CampaignId;

use analysis::campaign::StoredCampaign;
use analysis::report::{HandTransfers, ReportOptions, table2_rows, transfer_section};

use crate::AppState;
use crate::error::Result;

/// `?campaign=ID`.
#[derive(Debug, Deserialize)]
pub struct TransfersParams {
    /// The campaign (default: the newest one).
    pub campaign: Option<i64>,
}

/// `GET /api/transfers?campaign=ID`.
pub async fn list(
    State(d): State<AppState>,
    Query(p): Query<TransfersParams>,
) -> Result<Json<serde_json::Value>> {
    let id = match p.campaign {
        Some(id) => CampaignId(id),
        None => match d.store.campaign_overviews(None, 1).await?.first() {
            Some(c) => CampaignId(c.id),
            None => {
                return Ok(Json(serde_json::json!({
                    "campaign": null, "transfers": [], "table2": [], "gap": null,
                    "gap_note": "no campaign in the store yet",
                })));
            }
        },
    };
    let sc = StoredCampaign::load(&d.store, id).await?;
    let front = d.store.latest_front_rows(id).await?;
    let opts = ReportOptions {
        hand: HandTransfers::All,
        ..ReportOptions::default()
    };
    let section = transfer_section(&d.store, &sc, &front, &opts).await?;
    let table2 = match &section.normalisers {
        Some(n) => table2_rows(&section.transfers, n, |_| None)?,
        None => Vec::new(),
    };
    let formula = section.gap.as_ref().map(|g| analysis::formula(&g.fit));
    Ok(Json(serde_json::json!({
        "campaign": id.0,
        "transfers": section.transfers,
        "table2": table2,
        "any_emulated": section.any_emulated,
        "gap": section.gap,
        "formula": formula,
        "gap_note": section.gap_note,
    })))
}
