//! The page and its script and style, compiled into the binary (`include_str!`): no
//! CDN, no network at run time, no Node toolchain to build. The page is one HTML shell
//! with hash routes (`#/campaigns`, `#/campaign/3`, `#/transfers`, `#/workers`,
//! `#/bench`); the script draws every chart as hand-written SVG.

use axum::Router;
use axum::extract::Path;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use http::header::{CACHE_CONTROL, CONTENT_TYPE};

use crate::error::Error;

/// The HTML shell.
pub const INDEX_HTML: &str = include_str!("../assets/index.html");
/// The application script.
pub const APP_JS: &str = include_str!("../assets/app.js");
/// The style sheet.
pub const APP_CSS: &str = include_str!("../assets/app.css");

/// `/` and `/assets/{file}`.
pub fn routes() -> Router {
    Router::new()
        .route("/", get(index))
        .route("/assets/{file}", get(asset))
}

async fn index() -> Response {
    ([(CONTENT_TYPE, "text/html; charset=utf-8")], INDEX_HTML).into_response()
}

async fn asset(Path(file): Path<String>) -> Response {
    let (kind, body) = match file.as_str() {
        "app.js" => ("text/javascript; charset=utf-8", APP_JS),
        "app.css" => ("text/css; charset=utf-8", APP_CSS),
        _ => return Error::NotFound(format!("asset {file:?}")).into_response(),
    };
    ([(CONTENT_TYPE, kind), (CACHE_CONTROL, "no-cache")], body).into_response()
}
