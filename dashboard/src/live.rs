//! Live updates as server-sent events: the server looks every `live_interval` and sends
//! an event only when what it sees changed, so an idle page costs one small query a
//! second and no traffic; the page then fetches just what is new.
//!
//! | stream | event | data |
//! | --- | --- | --- |
//! | `/api/live/campaigns/{id}` | `progress` | the campaign's overview and its transfer counts |
//! | `/api/live/campaigns` | `campaigns` | the newest 100 campaigns' overviews |
//!
//! A failed look is sent as an `error` event (the stream goes on), so a store that is
//! briefly locked or restarting shows on the page instead of silently freezing it.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use futures::Stream;
use serde_json::json;
use store::{CampaignId, Store};

use crate::AppState;
use crate::campaigns::CampaignView;
use crate::error::Result;

/// `GET /api/live/campaigns/{id}`.
pub async fn campaign(
    State(d): State<AppState>,
    Path(id): Path<i64>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    let id = CampaignId(id);
    // A campaign that does not exist is a 404 now, not an endless stream of errors.
    d.store.get_campaign(id).await?;
    let store = d.store.clone();
    Ok(changes(d.live_interval, "progress", move || {
        let store = store.clone();
        async move { campaign_snapshot(&store, id).await }
    }))
}

async fn campaign_snapshot(store: &Store, id: CampaignId) -> Result<serde_json::Value> {
    let overview = CampaignView::of(store.campaign_overview(id).await?);
    let transfers = store.transfer_counts(Some(id)).await?;
    Ok(json!({ "campaign": overview, "transfers": transfers }))
}

/// `GET /api/live/campaigns`.
pub async fn campaigns(
    State(d): State<AppState>,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let store = d.store.clone();
    changes(d.live_interval, "campaigns", move || {
        let store = store.clone();
        async move {
            let rows = store.campaign_overviews(None, 100).await?;
            let views: Vec<CampaignView> = rows.into_iter().map(CampaignView::of).collect();
            Ok(json!({ "campaigns": views }))
        }
    })
}

/// A stream that calls `look` every `every` and sends its value as event `name` when
/// it differs from the last one sent (the first is always sent).
fn changes<F, Fut>(
    every: Duration,
    name: &'static str,
    look: F,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>>
where
    F: Fn() -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Result<serde_json::Value>> + Send,
{
    let mut ticker = tokio::time::interval(every);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let stream = futures::stream::unfold(
        (ticker, look, None::<String>),
        move |(mut ticker, look, mut last)| async move {
            loop {
                ticker.tick().await;
                let event = match look().await {
                    Ok(v) => {
                        let text = v.to_string();
                        if last.as_deref() == Some(text.as_str()) {
                            continue;
                        }
                        let e = Event::default().event(name).data(&text);
                        last = Some(text);
                        e
                    }
                    Err(e) => {
                        last = None;
                        Event::default()
                            .event("error")
                            .data(json!({ "error": e.to_string() }).to_string())
                    }
                };
                return Some((Ok(event), (ticker, look, last)));
            }
        },
    );
    Sse::new(stream).keep_alive(KeepAlive::default())
}
