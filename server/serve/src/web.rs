//! The browser console's files: `/` and the page routes (`/sessions/{id}`,
//! `/recordings/{id}`, `/trainees/{name}`, `/attempts/{id}`, `/class`) answer `index.html`; `/app/…` the console's own modules (`web/src/`);
//! `/vendor/…` the third-party modules `web/vendor.txt` lists from `web/node_modules/`.
//! Embedded in the binary at build time (`server/serve/build.rs`), or read from a web directory
//! on each request (`--web-dir`, for working on the console without rebuilding).

use super::error;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

mod embedded {
    include!(concat!(env!("OUT_DIR"), "/web_assets.rs"));
}

/// Where the console's files come from.
#[derive(Clone, Debug)]
pub enum WebFiles {
    /// Built into the binary.
    Embedded,
    /// A `web/` directory on disk (its `src/`, `vendor.txt` and `node_modules/`).
    Disk(std::path::PathBuf),
}

/// The `Content-Type` of a file by its extension.
fn content_type(path: &str) -> &'static str {
    match path.rsplit('.').next().unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "json" => "application/json",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        _ => "text/plain; charset=utf-8",
    }
}

impl WebFiles {
    /// The bytes of `path` (`app/…` or `vendor/…`), if it is one of the console's files.
    pub fn get(&self, path: &str) -> Option<Vec<u8>> {
        match self {
            Self::Embedded => embedded::ASSETS
                .iter()
                .find(|(name, _)| *name == path)
                .map(|(_, bytes)| bytes.to_vec()),
            Self::Disk(dir) => {
                // Plain relative names only: nothing outside the web directory.
                if path.split('/').any(|part| {
                    part.is_empty() || part == "." || part == ".." || part.contains('\\')
                }) {
                    return None;
                }
                let file = if let Some(app) = path.strip_prefix("app/") {
                    dir.join("src").join(app)
                } else {
                    let vendor = path.strip_prefix("vendor/")?;
                    let list = std::fs::read_to_string(dir.join("vendor.txt")).ok()?;
                    list.lines().map(str::trim).find(|l| *l == vendor)?;
                    dir.join("node_modules").join(vendor)
                };
                std::fs::read(file).ok()
            }
        }
    }
}

fn answer(files: &WebFiles, path: &str) -> Response {
    match files.get(path) {
        Some(bytes) => {
            let mut response = bytes.into_response();
            let headers = response.headers_mut();
            headers.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static(content_type(path)),
            );
            headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
            headers.insert(
                header::X_CONTENT_TYPE_OPTIONS,
                HeaderValue::from_static("nosniff"),
            );
            headers.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
            response
        }
        None if path.starts_with("vendor/") => error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no console file {path:?} (was `npm ci` run in web/ before the build?)"),
        ),
        None => error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no console file {path:?}"),
        ),
    }
}

/// `GET /`, `/sessions/{id}`, `/recordings/{id}`, `/trainees/{name}`, `/attempts/{id}`,
/// `/class`: the console's page (it routes itself).
pub async fn page(State(files): State<Arc<WebFiles>>) -> Response {
    answer(&files, "app/index.html")
}

/// `GET /app/{*path}`.
pub async fn app(State(files): State<Arc<WebFiles>>, Path(path): Path<String>) -> Response {
    answer(&files, &format!("app/{path}"))
}

/// `GET /vendor/{*path}`.
pub async fn vendor(State(files): State<Arc<WebFiles>>, Path(path): Path<String>) -> Response {
    answer(&files, &format!("vendor/{path}"))
}

/// The console's routes.
pub fn router(files: WebFiles) -> axum::Router {
    use axum::routing::get;
    axum::Router::new()
        .route("/", get(page))
        .route("/sessions/{id}", get(page))
        .route("/recordings/{id}", get(page))
        .route("/trainees/{name}", get(page))
        .route("/class", get(page))
        .route("/attempts/{id}", get(page))
        .route("/app/{*path}", get(app))
        .route("/vendor/{*path}", get(vendor))
        .with_state(Arc::new(files))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_files_stay_inside_the_web_directory() {
        let dir = std::env::temp_dir().join(format!("hydrotwin-web-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("src")).unwrap();
        std::fs::create_dir_all(dir.join("node_modules/pkg")).unwrap();
        std::fs::write(dir.join("src/index.html"), "page").unwrap();
        std::fs::write(dir.join("vendor.txt"), "# listed\npkg/listed.js\n").unwrap();
        std::fs::write(dir.join("node_modules/pkg/listed.js"), "ok").unwrap();
        std::fs::write(dir.join("node_modules/pkg/other.js"), "secret").unwrap();
        let files = WebFiles::Disk(dir.clone());
        assert_eq!(files.get("app/index.html").as_deref(), Some(&b"page"[..]));
        assert_eq!(
            files.get("vendor/pkg/listed.js").as_deref(),
            Some(&b"ok"[..])
        );
        assert_eq!(files.get("vendor/pkg/other.js"), None, "not listed");
        assert_eq!(files.get("app/../vendor.txt"), None);
        assert_eq!(files.get("app//etc/passwd"), None);
        assert_eq!(files.get("elsewhere/index.html"), None);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn the_page_and_every_listed_vendor_file_are_embedded() {
        let files = WebFiles::Embedded;
        assert!(files.get("app/index.html").is_some());
        let list = include_str!("../../../web/vendor.txt");
        for line in list
            .lines()
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
        {
            assert!(
                files.get(&format!("vendor/{line}")).is_some(),
                "{line} is not embedded: run `npm ci` in web/"
            );
        }
    }
}
