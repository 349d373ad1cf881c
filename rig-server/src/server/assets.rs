//! The page, embedded at build time so the binary serves it with no network and no npm, and
//! the headers that keep browsers from framing, sniffing or injecting into what the rig serves.

use axum::Router;
use axum::http::{HeaderMap, HeaderName, HeaderValue, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use tower::util::MapResponseLayer;

use super::state::AppState;

/// (URL path, content type, bytes).
const FILES: &[(&str, &str, &[u8])] = &[
    (
        "/",
        "text/html; charset=utf-8",
        include_bytes!("../../../web/index.html"),
    ),
    (
        "/app.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/app.js"),
    ),
    (
        "/charts.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/charts.js"),
    ),
    (
        "/js/api.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/api.js"),
    ),
    (
        "/js/batches.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/batches.js"),
    ),
    (
        "/js/board.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/board.js"),
    ),
    (
        "/js/dom.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/dom.js"),
    ),
    (
        "/js/fleet.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/fleet.js"),
    ),
    (
        "/js/form.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/form.js"),
    ),
    (
        "/js/live.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/live.js"),
    ),
    (
        "/js/state.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/state.js"),
    ),
    (
        "/js/trial.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/trial.js"),
    ),
    (
        "/js/trials.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/js/trials.js"),
    ),
    (
        "/style.css",
        "text/css; charset=utf-8",
        include_bytes!("../../../web/style.css"),
    ),
    (
        "/vendor/uPlot.iife.min.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/vendor/uPlot.iife.min.js"),
    ),
    (
        "/vendor/uPlot.min.css",
        "text/css; charset=utf-8",
        include_bytes!("../../../web/vendor/uPlot.min.css"),
    ),
    // The Foxglove layout for a trial's MCAP (docs/foxglove.md).
    (
        "/foxglove/hilrig.json",
        "application/json",
        include_bytes!("../../../docs/foxglove/hilrig.json"),
    ),
];

/// The page's policy: its scripts and styles are the files above (none inline, no `eval`), it
/// talks only to its own origin (`fetch` and the `/api/live` WebSocket — CSP Level 3 lets
/// `'self'` match `ws:`/`wss:` to the same host and port), its one form posts to `/api/login`,
/// and no other site may frame it.
pub const PAGE_CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
     connect-src 'self'; img-src 'self'; object-src 'none'; base-uri 'none'; \
     form-action 'self'; frame-ancestors 'none'";

/// Every other response's policy: no scripts, nothing loaded, no framing. The batch report
/// (`/api/batches/{id}/report`) is an HTML page with its stylesheet and SVG figures inline,
/// hence inline styles and nothing else.
pub const DOCUMENT_CSP: &str = "default-src 'none'; style-src 'unsafe-inline'; \
     object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// Insert whichever of the security headers `headers` lacks; `csp` is the policy unless it
/// already has one.
fn add_security_headers(headers: &mut HeaderMap, csp: &'static str) {
    let wanted: [(HeaderName, &'static str); 4] = [
        (header::CONTENT_SECURITY_POLICY, csp),
        (header::X_FRAME_OPTIONS, "DENY"),
        (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        (header::REFERRER_POLICY, "no-referrer"),
    ];
    for (name, value) in wanted {
        headers
            .entry(name)
            .or_insert_with(|| HeaderValue::from_static(value));
    }
}

fn file(content_type: &'static str, bytes: &'static [u8]) -> Response {
    let mut resp = (
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(content_type)),
            // The page changes with the binary; never serve a stale one after an upgrade.
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        bytes,
    )
        .into_response();
    add_security_headers(resp.headers_mut(), PAGE_CSP);
    resp
}

fn with_security_headers(mut resp: Response) -> Response {
    add_security_headers(resp.headers_mut(), DOCUMENT_CSP);
    resp
}

/// A layer for the whole router: every response gets `X-Frame-Options: DENY`,
/// `X-Content-Type-Options: nosniff`, `Referrer-Policy: no-referrer` and, unless it carries its
/// own (the page's files carry [`PAGE_CSP`]), the Content-Security-Policy [`DOCUMENT_CSP`].
pub fn security_headers() -> MapResponseLayer<fn(Response) -> Response> {
    MapResponseLayer::new(with_security_headers as fn(Response) -> Response)
}

/// Routes for every embedded file.
pub fn router() -> Router<AppState> {
    FILES.iter().fold(Router::new(), |r, &(path, ct, bytes)| {
        r.route(path, get(move || async move { file(ct, bytes) }))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The page's policy names every directive the page relies on and nothing looser.
    #[test]
    fn page_policy_allows_only_the_origin() {
        let directives: Vec<&str> = PAGE_CSP.split(';').map(str::trim).collect();
        for d in [
            "default-src 'none'",
            "script-src 'self'",
            "style-src 'self'",
            "connect-src 'self'",
            "object-src 'none'",
            "base-uri 'none'",
            "form-action 'self'",
            "frame-ancestors 'none'",
        ] {
            assert!(directives.contains(&d), "{d} missing from {PAGE_CSP}");
        }
        let sources: Vec<&str> = PAGE_CSP.split([' ', ';']).collect();
        for loose in [
            "'unsafe-inline'",
            "'unsafe-eval'",
            "*",
            "data:",
            "http:",
            "https:",
        ] {
            assert!(!sources.contains(&loose), "{loose} in {PAGE_CSP}");
        }
        assert!(!DOCUMENT_CSP.contains("script-src"));
        assert!(DOCUMENT_CSP.contains("default-src 'none'"));
    }

    /// The page's own files must load under its policy: no inline script or style, no inline
    /// event handler, no `javascript:` URL, and every `src`/`href` on the page's own origin.
    #[test]
    fn the_page_has_nothing_inline_or_foreign() {
        assert_eq!(FILES[0].0, "/");
        let html = std::str::from_utf8(FILES[0].2)
            .unwrap()
            .to_ascii_lowercase();
        assert!(!html.contains("<style"), "inline <style> in index.html");
        assert!(!html.contains(" style="), "style attribute in index.html");
        assert!(
            !html.contains("javascript:"),
            "javascript: URL in index.html"
        );
        for (i, _) in html.match_indices("<script") {
            let tag = &html[i..i + html[i..].find('>').unwrap()];
            assert!(tag.contains(" src=\"/"), "inline script: {tag}");
        }
        for (i, _) in html.match_indices(" on") {
            let rest = &html[i + 3..];
            let name: String = rest.chars().take_while(char::is_ascii_alphabetic).collect();
            assert!(
                name.is_empty() || !rest[name.len()..].starts_with('='),
                "inline event handler on{name} in index.html"
            );
        }
        for attr in [" src=\"", " href=\""] {
            for (i, _) in html.match_indices(attr) {
                let url = &html[i + attr.len()..];
                assert!(
                    url.starts_with('/') && !url.starts_with("//") || url.starts_with('#'),
                    "index.html loads {}",
                    &url[..url.find('"').unwrap()]
                );
            }
        }
        for &(path, ct, bytes) in FILES {
            if ct.starts_with("text/css") {
                let css = String::from_utf8_lossy(bytes);
                assert!(!css.contains("url("), "{path} loads a url()");
                assert!(!css.contains("@import"), "{path} imports a stylesheet");
            }
        }
    }

    /// The module specifiers of one script: `import ... from "x"`, `import "x"` and
    /// `export ... from "x"`, one statement's `from` on the line that ends it.
    fn import_specifiers(js: &str) -> Vec<&str> {
        let mut out = Vec::new();
        for line in js.lines().map(str::trim_start) {
            if !(line.starts_with("import") || line.starts_with("export") || line.starts_with('}'))
            {
                continue;
            }
            let rest = line
                .find(" from ")
                .map(|i| &line[i + " from ".len()..])
                .or_else(|| line.strip_prefix("import "));
            let Some(rest) = rest else { continue };
            let Some(quote) = rest.chars().next().filter(|&c| c == '"' || c == '\'') else {
                continue;
            };
            let spec = &rest[1..];
            out.push(&spec[..spec.find(quote).expect("closing quote of a specifier")]);
        }
        out
    }

    /// `spec` resolved against the URL path of the script that imports it.
    fn resolve(from: &str, spec: &str) -> String {
        assert!(
            spec.starts_with("./") || spec.starts_with("../") || spec.starts_with('/'),
            "{from} imports {spec:?}: only paths on the page's origin (no bare names, no URLs)"
        );
        assert!(!spec.starts_with("//"), "{from} imports {spec:?}");
        let mut parts: Vec<&str> = if spec.starts_with('/') {
            Vec::new()
        } else {
            let dir = &from[..from.rfind('/').unwrap()];
            dir.split('/').filter(|p| !p.is_empty()).collect()
        };
        for p in spec.split('/').filter(|p| !p.is_empty()) {
            match p {
                "." => {}
                ".." => {
                    assert!(
                        parts.pop().is_some(),
                        "{from} imports {spec:?}: above the root"
                    );
                }
                p => parts.push(p),
            }
        }
        format!("/{}", parts.join("/"))
    }

    /// The page loads its scripts with no bundler: classic and module `<script src>` in
    /// index.html and modules importing one another by path. Every script so named must be
    /// embedded as JavaScript, every embedded script must be loaded by the page, and no script
    /// may use what the page's policy forbids (`eval`, `new Function`) or import at run time.
    #[test]
    fn every_script_the_page_loads_is_embedded_and_loaded() {
        let scripts: std::collections::BTreeMap<&str, &str> = FILES
            .iter()
            .filter(|(_, ct, _)| ct.starts_with("text/javascript"))
            .map(|&(path, _, bytes)| (path, std::str::from_utf8(bytes).unwrap()))
            .collect();
        let html = std::str::from_utf8(FILES[0].2).unwrap();
        let mut modules = Vec::new();
        let mut loaded = std::collections::BTreeSet::new();
        for (i, _) in html.match_indices("<script") {
            let tag = &html[i..i + html[i..].find('>').unwrap()];
            let src = tag.split("src=\"").nth(1).expect("a script's src");
            let src = &src[..src.find('"').unwrap()];
            assert!(
                scripts.contains_key(src),
                "index.html loads {src}, not embedded"
            );
            assert!(
                loaded.insert(src.to_owned()),
                "index.html loads {src} twice"
            );
            if tag.contains("type=\"module\"") {
                modules.push(src.to_owned());
            }
        }
        assert!(!modules.is_empty(), "index.html loads no module");
        while let Some(module) = modules.pop() {
            let js = scripts[module.as_str()];
            for spec in import_specifiers(js) {
                let path = resolve(&module, spec);
                assert!(
                    scripts.contains_key(path.as_str()),
                    "{module} imports {spec} ({path}), not embedded"
                );
                if loaded.insert(path.clone()) {
                    modules.push(path);
                }
            }
        }
        for (&path, js) in &scripts {
            assert!(
                loaded.contains(path),
                "{path} is embedded but nothing loads it"
            );
            if path.starts_with("/vendor/") {
                continue;
            }
            for banned in ["eval(", "new Function(", "import("] {
                assert!(!js.contains(banned), "{path} uses {banned}");
            }
        }
    }

    #[test]
    fn the_page_files_carry_the_page_policy() {
        for &(path, ct, bytes) in FILES {
            let resp = file(ct, bytes);
            let h = resp.headers();
            assert_eq!(h[header::CONTENT_SECURITY_POLICY], PAGE_CSP, "{path}");
            assert_eq!(h[header::X_FRAME_OPTIONS], "DENY", "{path}");
            assert_eq!(h[header::X_CONTENT_TYPE_OPTIONS], "nosniff", "{path}");
            assert_eq!(h[header::REFERRER_POLICY], "no-referrer", "{path}");
        }
    }

    #[test]
    fn the_layer_keeps_a_policy_a_response_has() {
        let page = with_security_headers(file("text/html", b""));
        assert_eq!(page.headers()[header::CONTENT_SECURITY_POLICY], PAGE_CSP);
        assert_eq!(
            page.headers()
                .get_all(header::X_FRAME_OPTIONS)
                .iter()
                .count(),
            1
        );
        let other = with_security_headers("{}".into_response());
        assert_eq!(
            other.headers()[header::CONTENT_SECURITY_POLICY],
            DOCUMENT_CSP
        );
        assert_eq!(other.headers()[header::X_FRAME_OPTIONS], "DENY");
        assert_eq!(other.headers()[header::REFERRER_POLICY], "no-referrer");
    }

    /// Through a router, as `app` would layer it: a route's response, the fallback's 404, and a
    /// page file all come out with the headers, the page file with its own policy.
    #[tokio::test]
    async fn the_layer_covers_routes_and_the_fallback() {
        use axum::body::Body;
        use axum::http::{Request, StatusCode};
        use tower::ServiceExt;

        let app: Router = Router::new()
            .route("/api/thing", get(|| async { "{}" }))
            .route("/page", get(|| async { file("text/html", b"<p>") }))
            .layer(security_headers());
        for (uri, status, csp) in [
            ("/api/thing", StatusCode::OK, DOCUMENT_CSP),
            ("/nowhere", StatusCode::NOT_FOUND, DOCUMENT_CSP),
            ("/page", StatusCode::OK, PAGE_CSP),
        ] {
            let req = Request::get(uri).body(Body::empty()).unwrap();
            let resp = app.clone().oneshot(req).await.unwrap();
            assert_eq!(resp.status(), status, "{uri}");
            let h = resp.headers();
            assert_eq!(h[header::CONTENT_SECURITY_POLICY], csp, "{uri}");
            assert_eq!(h[header::X_FRAME_OPTIONS], "DENY", "{uri}");
            assert_eq!(h[header::X_CONTENT_TYPE_OPTIONS], "nosniff", "{uri}");
            assert_eq!(h[header::REFERRER_POLICY], "no-referrer", "{uri}");
        }
    }
}
