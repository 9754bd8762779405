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
    "/js/state.js" => "js/state.js", "text/javascript; charset=utf-8";
    "/js/api.js" => "js/api.js", "text/javascript; charset=utf-8";
    "/js/auth.js" => "js/auth.js", "text/javascript; charset=utf-8";
    "/js/stream.js" => "js/stream.js", "text/javascript; charset=utf-8";
    "/js/view.js" => "js/view.js", "text/javascript; charset=utf-8";
    "/js/draw.js" => "js/draw.js", "text/javascript; charset=utf-8";
    "/js/panels.js" => "js/panels.js", "text/javascript; charset=utf-8";
    "/js/history.js" => "js/history.js", "text/javascript; charset=utf-8";
    "/js/export.js" => "js/export.js", "text/javascript; charset=utf-8";
    "/js/align.js" => "js/align.js", "text/javascript; charset=utf-8";
    "/js/zones.js" => "js/zones.js", "text/javascript; charset=utf-8";
    "/js/camera.js" => "js/camera.js", "text/javascript; charset=utf-8";
}

/// The response serving `a`.
pub fn response(a: &Asset) -> Response {
    ([(header::CONTENT_TYPE, a.content_type), (header::CACHE_CONTROL, "no-cache")], a.body).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_module_the_dashboard_imports_is_served() {
        let served: Vec<&str> = ASSETS.iter().map(|a| a.path).collect();
        for a in ASSETS.iter().filter(|a| a.path.ends_with(".js")) {
            for line in a.body.lines().filter(|l| l.starts_with("import ")) {
                let Some(spec) = line.split('"').nth(1) else { continue };
                let dir = a.path.rsplit_once('/').map_or("", |(d, _)| d);
                let path = format!("{dir}/{}", spec.trim_start_matches("./"));
                assert!(served.contains(&path.as_str()), "{} imports {spec} ({path}), which is not served", a.path);
            }
        }
    }
}
