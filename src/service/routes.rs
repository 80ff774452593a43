//! Every route and layer of the service, in one place, top to bottom.

use super::{auth, handlers, metrics, studies, AppState};
use axum::extract::{DefaultBodyLimit, MatchedPath};
use axum::http::{header, HeaderName, HeaderValue, Method, Request, Response};
use axum::middleware::from_fn_with_state;
use axum::routing::{get, post};
use axum::Router;
use std::sync::Arc;
use std::time::Duration;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;
use tracing::Span;

/// The request id header: taken from the request, or generated, and echoed on every
/// response.
pub const REQUEST_ID: &str = "x-request-id";

pub fn router(state: Arc<AppState>) -> Router {
    // The API proper: behind the API keys when any is configured.
    let v1 = Router::new()
        .route("/v1/runs", post(handlers::run))
        .route("/v1/modes", post(handlers::modes))
        .route("/v1/validate", post(handlers::validate))
        .route("/v1/sweeps", post(studies::sweeps))
        .route("/v1/measurements", post(studies::measurements))
        .route("/v1/critical", post(studies::critical))
        .route("/v1/examples", get(handlers::examples))
        .route("/v1/examples/{name}", get(handlers::example))
        .route("/v1/limits", get(handlers::limits))
        .route_layer(from_fn_with_state(state.clone(), auth::require_api_key));
    // Operations: always open.
    let open = Router::new()
        .route("/healthz", get(handlers::healthz))
        .route("/readyz", get(handlers::readyz))
        .route("/metrics", get(handlers::metrics))
        .route("/openapi.json", get(handlers::openapi));

    // Layers wrap what is above them: the last one added sees the request first.
    v1.merge(open)
        .merge(crate::web::routes())
        .fallback(handlers::not_found)
        .method_not_allowed_fallback(handlers::method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.limits.max_body_bytes))
        .layer(from_fn_with_state(state.clone(), metrics::record))
        .layer(cors(&state.config.cors_origins))
        .layer(PropagateRequestIdLayer::new(HeaderName::from_static(
            REQUEST_ID,
        )))
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(request_span)
                .on_request(())
                .on_response(log_response)
                .on_eos(log_end_of_stream)
                .on_failure(log_failure),
        )
        .layer(SetRequestIdLayer::new(
            HeaderName::from_static(REQUEST_ID),
            MakeRequestUuid,
        ))
        .layer(axum::middleware::map_request(drop_unsafe_request_id))
        .with_state(state)
}

/// CORS for the configured origins (`*` for any); none configured: no CORS headers.
fn cors(origins: &[String]) -> CorsLayer {
    let allow = if origins.iter().any(|o| o == "*") {
        AllowOrigin::any()
    } else {
        AllowOrigin::list(origins.iter().filter_map(|o| HeaderValue::from_str(o).ok()))
    };
    CorsLayer::new()
        .allow_origin(allow)
        .allow_methods([Method::GET, Method::POST])
        .allow_headers([
            header::CONTENT_TYPE,
            header::ACCEPT,
            header::AUTHORIZATION,
            HeaderName::from_static(REQUEST_ID),
        ])
        .expose_headers([HeaderName::from_static(REQUEST_ID), header::RETRY_AFTER])
        .max_age(Duration::from_secs(600))
}

/// Longest request id taken from a client.
pub const MAX_REQUEST_ID_LEN: usize = 128;

/// Whether a client's request id is safe to log and echo: 1 to [`MAX_REQUEST_ID_LEN`]
/// characters of `A-Z a-z 0-9 - _ . : /`.
pub fn is_safe_request_id(id: &[u8]) -> bool {
    !id.is_empty()
        && id.len() <= MAX_REQUEST_ID_LEN
        && id
            .iter()
            .all(|b| b.is_ascii_alphanumeric() || b"-_.:/".contains(b))
}

/// An unsafe request id is dropped, so that a generated one replaces it.
async fn drop_unsafe_request_id<B>(mut req: Request<B>) -> Request<B> {
    let headers = req.headers_mut();
    let all_safe = headers
        .get_all(REQUEST_ID)
        .iter()
        .all(|v| is_safe_request_id(v.as_bytes()));
    if !all_safe || headers.get_all(REQUEST_ID).iter().count() > 1 {
        headers.remove(REQUEST_ID);
    }
    req
}

fn request_span<B>(req: &Request<B>) -> Span {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or("unmatched", |p| p.as_str());
    let id = req
        .headers()
        .get(REQUEST_ID)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("-");
    // A method is a token, a route one of ours, a request id of the safe charset: none can
    // hold a space or a quote. A path can hold quotes and backslashes: percent-encoded here,
    // so that no value can forge another field of a text log.
    let path = req.uri().path().replace('"', "%22").replace('\\', "%5C");
    tracing::info_span!(
        "request",
        request_id = %id,
        method = %req.method(),
        route = %route,
        path = %path,
    )
}

fn log_response<B>(res: &Response<B>, latency: Duration, _span: &Span) {
    // A refusal for capacity is routine and can come thousands of times a second under
    // overload: counted in /metrics, logged at debug only, so that shedding stays cheap.
    if res.status() == axum::http::StatusCode::SERVICE_UNAVAILABLE {
        tracing::debug!(status = 503, duration_s = latency.as_secs_f64(), "response");
        return;
    }
    tracing::info!(
        status = res.status().as_u16(),
        duration_s = latency.as_secs_f64(),
        "response"
    );
}

/// 5xx responses but 503 (routine, see [`log_response`]) and bodies that ended
/// abnormally (a CSV stream of a failed run).
fn log_failure(
    failure: tower_http::classify::ServerErrorsFailureClass,
    latency: Duration,
    _span: &Span,
) {
    if matches!(
        failure,
        tower_http::classify::ServerErrorsFailureClass::StatusCode(s) if s.as_u16() == 503
    ) {
        return;
    }
    tracing::warn!(failure = ?failure.to_string(), duration_s = latency.as_secs_f64(), "failed");
}

fn log_end_of_stream(_trailers: Option<&axum::http::HeaderMap>, total: Duration, _span: &Span) {
    tracing::info!(duration_s = total.as_secs_f64(), "stream ended");
}
