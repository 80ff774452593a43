//! The web page at `GET /`: one HTML page, its scripts and styles, and the vendored uPlot,
//! all embedded in the binary (no CDN, no build step at run time). The page talks to the
//! same public API as every other client (`/v1/examples`, `/v1/runs`, `/v1/validate`,
//! `/v1/sweeps`, `/v1/critical`). Each concern of the page is an ES module of its own
//! (`app.js` wires them); every module is listed here.
//!
//! Caching: the page's own files keep stable names, so they are served with an `ETag`
//! (SHA-256 of the embedded bytes) and `Cache-Control: no-cache`: a browser revalidates
//! and gets `304 Not Modified` until the binary changes. The vendored library has its
//! version in its path and never changes under that path, so it is `immutable`.

use axum::extract::Path;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use sha2::{Digest, Sha256};
use std::sync::OnceLock;

/// How long a browser may keep an asset without asking again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Caching {
    /// Revalidate every time (ETag): the page's own files.
    Revalidate,
    /// Versioned path, never changes: the vendored library.
    Immutable,
}

/// One embedded file.
struct Asset {
    /// Path under `/assets/` (the page itself is `index.html`, served at `/`).
    path: &'static str,
    content_type: &'static str,
    caching: Caching,
    bytes: &'static [u8],
}

macro_rules! asset {
    ($path:literal, $ct:literal, $caching:expr) => {
        Asset {
            path: $path,
            content_type: $ct,
            caching: $caching,
            bytes: include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/web/", $path)),
        }
    };
}

/// Every file the page loads. `index.html` references them as `/assets/<path>`.
static ASSETS: &[Asset] = &[
    asset!(
        "index.html",
        "text/html; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "app.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "lib.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "fields.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "dom.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "state.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "run.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "form.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "problems.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "stream.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "tables.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "kinematics.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "machine.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "history.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "sweep.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "exports.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "worker.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "batch.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "decimation.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "decimation-worker.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!(
        "plots.js",
        "text/javascript; charset=utf-8",
        Caching::Revalidate
    ),
    asset!("style.css", "text/css; charset=utf-8", Caching::Revalidate),
    asset!("favicon.svg", "image/svg+xml", Caching::Revalidate),
    asset!(
        "vendor/uplot-1.6.32/uPlot.iife.min.js",
        "text/javascript; charset=utf-8",
        Caching::Immutable
    ),
    asset!(
        "vendor/uplot-1.6.32/uPlot.min.css",
        "text/css; charset=utf-8",
        Caching::Immutable
    ),
    asset!(
        "vendor/uplot-1.6.32/LICENSE",
        "text/plain; charset=utf-8",
        Caching::Immutable
    ),
];

/// The page's Content-Security-Policy: everything from this origin, nothing inline, no
/// framing. uPlot styles its elements through the CSSOM, which `style-src` does not govern.
const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self'; \
                   img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; \
                   base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// The routes of the page: `GET /` and `GET /assets/{path}` (HEAD comes with GET).
pub fn routes<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route("/", get(index))
        .route("/assets/{*path}", get(asset))
}

async fn index(headers: HeaderMap) -> Response {
    match find("index.html") {
        Some(i) => serve(i, &headers),
        None => StatusCode::NOT_FOUND.into_response(),
    }
}

async fn asset(Path(path): Path<String>, headers: HeaderMap) -> Response {
    match find(&path) {
        // The page is served at `/` only, so there is one URL to cache.
        Some(i) if path != "index.html" => serve(i, &headers),
        _ => (
            StatusCode::NOT_FOUND,
            [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
            "no such asset\n",
        )
            .into_response(),
    }
}

fn find(path: &str) -> Option<usize> {
    ASSETS.iter().position(|a| a.path == path)
}

/// Strong ETags of the embedded files, computed once.
fn etag(index: usize) -> &'static str {
    static ETAGS: OnceLock<Vec<String>> = OnceLock::new();
    let tags = ETAGS.get_or_init(|| {
        ASSETS
            .iter()
            .map(|a| {
                let digest = Sha256::digest(a.bytes);
                let hex: String = digest[..12].iter().map(|b| format!("{b:02x}")).collect();
                format!("\"{hex}\"")
            })
            .collect()
    });
    &tags[index]
}

/// Whether an `If-None-Match` header matches the tag (`*`, or one of a list; weak
/// comparison, as RFC 9110 §13.1.2 prescribes for this header).
fn matches(if_none_match: &str, tag: &str) -> bool {
    if_none_match.split(',').map(str::trim).any(|candidate| {
        candidate == "*" || candidate.strip_prefix("W/").unwrap_or(candidate) == tag
    })
}

fn serve(index: usize, request: &HeaderMap) -> Response {
    let a = &ASSETS[index];
    let tag = etag(index);
    let cache = match a.caching {
        Caching::Revalidate => "no-cache",
        Caching::Immutable => "public, max-age=31536000, immutable",
    };
    let mut headers = HeaderMap::new();
    headers.insert(header::ETAG, HeaderValue::from_static(tag));
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static(cache));
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    if a.path == "index.html" {
        headers.insert(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CSP),
        );
        headers.insert(
            header::REFERRER_POLICY,
            HeaderValue::from_static("no-referrer"),
        );
    }
    let revalidated = request
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| matches(v, tag));
    if revalidated {
        return (StatusCode::NOT_MODIFIED, headers).into_response();
    }
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(a.content_type),
    );
    (StatusCode::OK, headers, a.bytes).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    const UPLOT: &str = "vendor/uplot-1.6.32";

    /// Serve the page's routes on a free loopback port, as the service does.
    async fn start() -> String {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().expect("addr");
        tokio::spawn(async move { axum::serve(listener, routes::<()>()).await });
        format!("http://{addr}")
    }

    async fn get(base: &str, path: &str, if_none_match: Option<&str>) -> reqwest::Response {
        let mut req = reqwest::Client::new().get(format!("{base}{path}"));
        if let Some(tag) = if_none_match {
            req = req.header(header::IF_NONE_MATCH, tag);
        }
        req.send().await.expect("response")
    }

    fn header_of(r: &reqwest::Response, name: header::HeaderName) -> String {
        r.headers()
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string()
    }

    #[tokio::test]
    async fn index_is_html_with_csp_and_revalidation() {
        let base = start().await;
        let r = get(&base, "/", None).await;
        assert_eq!(r.status(), StatusCode::OK);
        assert_eq!(
            header_of(&r, header::CONTENT_TYPE),
            "text/html; charset=utf-8"
        );
        assert_eq!(header_of(&r, header::CACHE_CONTROL), "no-cache");
        assert!(header_of(&r, header::CONTENT_SECURITY_POLICY).contains("default-src 'self'"));
        let tag = header_of(&r, header::ETAG);
        assert!(tag.starts_with('"') && tag.len() == 26, "{tag}");
        let again = get(&base, "/", Some(&tag)).await;
        assert_eq!(again.status(), StatusCode::NOT_MODIFIED);
        let weak = get(&base, "/", Some(&format!("\"other\", W/{tag}"))).await;
        assert_eq!(weak.status(), StatusCode::NOT_MODIFIED);
        let stale = get(&base, "/", Some("\"other\"")).await;
        assert_eq!(stale.status(), StatusCode::OK);
        let head = reqwest::Client::new()
            .head(format!("{base}/"))
            .send()
            .await
            .expect("HEAD");
        assert_eq!(head.status(), StatusCode::OK);
    }

    #[tokio::test]
    async fn every_embedded_file_is_served_with_its_type_and_is_used() {
        let base = start().await;
        let text = |p: &str| {
            let i = find(p).expect("embedded");
            std::str::from_utf8(ASSETS[i].bytes).expect("utf-8")
        };
        let html = text("index.html");
        let scripts: Vec<&str> = ASSETS
            .iter()
            .filter(|a| a.path.ends_with(".js") && !a.path.starts_with(UPLOT))
            .map(|a| text(a.path))
            .collect();
        for a in ASSETS.iter().filter(|a| a.path != "index.html") {
            let r = get(&base, &format!("/assets/{}", a.path), None).await;
            assert_eq!(r.status(), StatusCode::OK, "{}", a.path);
            assert_eq!(header_of(&r, header::CONTENT_TYPE), a.content_type);
            assert_eq!(header_of(&r, header::X_CONTENT_TYPE_OPTIONS), "nosniff");
            let immutable = header_of(&r, header::CACHE_CONTROL).contains("immutable");
            assert_eq!(immutable, a.path.starts_with(UPLOT), "{}", a.path);
            assert_eq!(r.bytes().await.expect("body").as_ref(), a.bytes);
            let used = html.contains(&format!("/assets/{}", a.path))
                || scripts.iter().any(|js| {
                    js.contains(&format!("from \"./{}\"", a.path))
                        || js.contains(&format!("\"/assets/{}\"", a.path))
                })
                || a.path.ends_with("LICENSE");
            assert!(used, "{} is embedded but never loaded", a.path);
        }
    }

    #[tokio::test]
    async fn unknown_assets_and_the_page_under_assets_are_404() {
        let base = start().await;
        for path in [
            "/assets/nope.js",
            "/assets/index.html",
            "/assets/..%2FCargo.toml",
        ] {
            let r = get(&base, path, None).await;
            assert_eq!(r.status(), StatusCode::NOT_FOUND, "{path}");
        }
    }

    #[test]
    fn if_none_match_lists() {
        assert!(matches("*", "\"a\""));
        assert!(matches("\"b\", \"a\"", "\"a\""));
        assert!(matches("W/\"a\"", "\"a\""));
        assert!(!matches("\"b\"", "\"a\""));
    }
}
