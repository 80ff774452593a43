//! The one error type of the HTTP transport: every refusal, whatever produced it (the
//! pipeline's validation, an axum rejection, routing, auth, capacity), becomes an RFC 9457
//! `application/problem+json` response here and nowhere else.

use crate::error::{InputError, Violation};
use crate::problem::Problem;
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

/// Media type of every error body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// Why a request got no stream.
#[derive(Debug, Clone, PartialEq)]
pub enum ApiError {
    /// The pipeline refused the body: 400 (malformed JSON) or 422 (schema, physics, limits).
    Input(InputError),
    /// The request body could not be read: 400.
    BodyRead(String),
    /// The body is larger than `max_body_bytes`: 413.
    PayloadTooLarge { limit: usize },
    /// `Content-Type` is not `application/json`: 415.
    UnsupportedMediaType { got: Option<String> },
    /// A `charset` other than UTF-8: 415.
    UnsupportedCharset { got: String },
    /// A `Content-Encoding` other than `identity`: 415.
    UnsupportedEncoding { got: String },
    /// The body did not arrive within `body_read_timeout_s`: 408.
    BodyTimeout { limit_s: f64 },
    /// No offered media type satisfies `Accept`: 406.
    NotAcceptable { offered: Vec<&'static str> },
    /// A path parameter that cannot be decoded: 400.
    BadPath(String),
    /// No such resource: 404.
    NotFound(String),
    /// The path exists, the method does not: 405 (axum adds `Allow`).
    MethodNotAllowed,
    /// API keys are configured and the request has none that matches: 401.
    Unauthorized,
    /// Every run permit is taken and the wait queue is full (or this request waited in it
    /// for `max_queue_wait_s`): 503 with `Retry-After: 1`.
    AtCapacity {
        max_concurrent_runs: usize,
        max_queued_runs: usize,
    },
    /// The server is draining: 503.
    ShuttingDown,
    /// The preparation memory budget is taken by other requests now: 503 with
    /// `Retry-After: 1`.
    PreparationBusy,
    /// The computation failed inside before anything was sent (a bug, logged with
    /// details): 503 rather than 500 so that clients see a refusal, never a crash.
    Internal(String),
}

impl ApiError {
    /// The problem document of this error.
    pub fn problem(&self) -> Problem {
        match self {
            ApiError::Input(e) => Problem::from(e),
            ApiError::BodyRead(why) => Problem::new(
                400,
                "body-read",
                "The request body could not be read",
                why.clone(),
            ),
            ApiError::PayloadTooLarge { limit } => Problem::new(
                413,
                "limit",
                "The request body is too large",
                format!("the body exceeds the limit max_body_bytes = {limit} bytes"),
            )
            .with_errors(vec![Violation::new(
                "",
                format!("max_body_bytes = {limit}"),
            )]),
            ApiError::UnsupportedMediaType { got } => Problem::new(
                415,
                "unsupported-media-type",
                "Unsupported Content-Type",
                format!(
                    "the body must be sent as application/json, got {}",
                    got.as_deref().unwrap_or("no Content-Type")
                ),
            ),
            ApiError::UnsupportedCharset { got } => Problem::new(
                415,
                "unsupported-media-type",
                "Unsupported charset",
                format!("the body must be UTF-8 JSON (charset=utf-8 or none), got charset={got:?}"),
            ),
            ApiError::UnsupportedEncoding { got } => Problem::new(
                415,
                "unsupported-media-type",
                "Unsupported Content-Encoding",
                format!(
                    "the body must be sent without a content coding (identity), got \
                     Content-Encoding: {got:?}"
                ),
            ),
            ApiError::BodyTimeout { limit_s } => Problem::new(
                408,
                "timeout",
                "The request body arrived too slowly",
                format!(
                    "the body was not received within the limit body_read_timeout_s = {limit_s} s"
                ),
            ),
            ApiError::NotAcceptable { offered } => Problem::new(
                406,
                "not-acceptable",
                "No acceptable media type",
                format!(
                    "the Accept header matches none of the media types offered here: {}",
                    offered.join(", ")
                ),
            ),
            ApiError::BadPath(why) => {
                Problem::new(400, "bad-path", "The path cannot be decoded", why.clone())
            }
            ApiError::NotFound(what) => Problem::new(404, "not-found", "Not found", what.clone()),
            ApiError::MethodNotAllowed => Problem::new(
                405,
                "method-not-allowed",
                "Method not allowed",
                "this path does not accept the method; see the Allow header",
            ),
            ApiError::Unauthorized => Problem::new(
                401,
                "unauthorized",
                "Authentication required",
                "send `Authorization: Bearer <key>` with a configured API key",
            ),
            ApiError::AtCapacity {
                max_concurrent_runs,
                max_queued_runs,
            } => Problem::new(
                503,
                "capacity",
                "Every run slot is busy",
                format!(
                    "{max_concurrent_runs} runs are in progress (max_concurrent_runs) and \
                     {max_queued_runs} may wait for one (max_queued_runs); retry later"
                ),
            ),
            ApiError::PreparationBusy => Problem::new(
                503,
                "capacity",
                "The preparation budget is taken",
                "other requests are being prepared and hold the memory this one needs \
                 (preparation_budget_bytes); retry later",
            ),
            ApiError::ShuttingDown => Problem::new(
                503,
                "shutdown",
                "The server is shutting down",
                "retry on another instance",
            ),
            ApiError::Internal(what) => Problem::new(
                503,
                "internal",
                "The computation failed",
                format!("an internal error stopped the computation: {what}"),
            ),
        }
    }
}

impl From<InputError> for ApiError {
    fn from(e: InputError) -> Self {
        ApiError::Input(e)
    }
}

impl From<PathRejection> for ApiError {
    fn from(e: PathRejection) -> Self {
        ApiError::BadPath(e.body_text())
    }
}

/// Bytes rejections: the length limit is 413 (the caller supplies the limit), anything
/// else a body that could not be read.
pub fn body_rejection(e: BytesRejection, limit: usize) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::PayloadTooLarge { limit }
    } else {
        ApiError::BodyRead(e.body_text())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let problem = self.problem();
        let status =
            StatusCode::from_u16(problem.status).unwrap_or(StatusCode::SERVICE_UNAVAILABLE);
        let body = serde_json::to_vec(&problem).unwrap_or_default();
        let mut response = (
            status,
            [(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON))],
            body,
        )
            .into_response();
        let headers = response.headers_mut();
        match self {
            ApiError::AtCapacity { .. } | ApiError::PreparationBusy => {
                headers.insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
            }
            ApiError::Unauthorized => {
                headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            _ => {}
        }
        response
    }
}
