//! The dashboard (`web/`), compiled into the binary: plain ES modules, no build step.

use axum::http::header;
use axum::response::{IntoResponse, Response};

/// One file of the dashboard.
#[derive(Debug, Clone, Copy)]
pub struct Asset {
    /// The URL path it is served at.
    pub path: &'static str,
    /// Its `Content-Type`.
    pub content_type: &'static str,
    /// The file.
    pub body: &'static str,
}

macro_rules! web {
    ($($path:literal => $file:literal, $kind:literal;)*) => {
        /// Every file of `web/` the dashboard loads.
        pub const ASSETS: &[Asset] = &[$(Asset { path: $path, content_type: $kind, body: include_str!(concat!("../../../web/", $file)) },)*];
    };
}

web! {
    "/" => "index.html", "text/html; charset=utf-8";
    "/style.css" => "style.css", "text/css; charset=utf-8";
    "/app.js" => "app.js", "text/javascript; charset=utf-8";
}

/// The response serving `a`.
pub fn response(a: &Asset) -> Response {
    ([(header::CONTENT_TYPE, a.content_type), (header::CACHE_CONTROL, "no-cache")], a.body).into_response()
}
