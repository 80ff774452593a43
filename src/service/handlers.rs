//! Thin handlers: negotiate, extract, call the pipeline, hand the result to the transport.
//! No arithmetic here; every number comes from the pipeline or the model types.

use super::error::{body_rejection, ApiError};
use super::media::{self, MODES_FORMATS, RUN_FORMATS};
use super::streaming::{self, blocking, Budget, Job};
use super::AppState;
use super::PublishedLimits;
use crate::model::RunRequest;
use crate::pipeline::{self, Prepared};
use axum::extract::rejection::PathRejection;
use axum::extract::{FromRequest, Path, RawQuery, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::Json;
use bytes::Bytes;
use schemars::JsonSchema;
use serde::Serialize;
use std::sync::Arc;

type Shared = State<Arc<AppState>>;

/// A request body declared as JSON and within `max_body_bytes`; checked before any
/// parsing, so that the wrong media type is 415 and an oversized body 413.
pub struct JsonBody(pub Bytes);

impl FromRequest<Arc<AppState>> for JsonBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &Arc<AppState>) -> Result<Self, ApiError> {
        let headers = req.headers();
        media::check_json_body(
            headers.get(header::CONTENT_TYPE),
            headers.get(header::CONTENT_ENCODING),
        )?;
        let limit = state.config.limits.max_body_bytes;
        // A declared size over the limit is refused before any byte is read (no
        // `100 Continue`, no wait for a body that may never come).
        let declared = headers
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<u64>().ok());
        if declared.is_some_and(|n| n > limit as u64) {
            return Err(ApiError::PayloadTooLarge { limit });
        }
        let timeout = state.config.body_read_timeout;
        match tokio::time::timeout(timeout, Bytes::from_request(req, state)).await {
            Ok(read) => read.map(JsonBody).map_err(|e| body_rejection(e, limit)),
            Err(_) => Err(ApiError::BodyTimeout {
                limit_s: timeout.as_secs_f64(),
            }),
        }
    }
}

/// Parse, validate and assemble on the blocking pool, before any response starts, within
/// the preparation memory budget.
async fn prepare(state: &AppState, body: Bytes) -> Result<Prepared, ApiError> {
    let limits = state.config.limits.clone();
    let budget = Budget::new(state);
    blocking(move || {
        let _parsing = budget.reserve(crate::budget::parse_bytes(body.len()))?;
        let request = RunRequest::parse(&body)?;
        // A run whose estimate exceeds its limits is refused before any work.
        request.check_settings(&limits)?;
        crate::budget::admit(&request, &limits)?;
        let n = crate::budget::dofs(&request);
        let _assembly = if n <= limits.max_dofs {
            Some(budget.reserve(crate::budget::request_assembly_bytes(&request))?)
        } else {
            None // refused by validation before anything of size n is built
        };
        pipeline::prepare(request, &limits).map_err(ApiError::from)
    })
    .await?
}

/// `POST /v1/runs`: the event stream of a run.
pub async fn run(
    State(state): Shared,
    headers: HeaderMap,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    let format = media::negotiate(headers.get(header::ACCEPT), RUN_FORMATS)?;
    // The permit first (or a place in the queue for one): at capacity the answer is an
    // immediate 503, without parsing.
    let permit = streaming::wait_for_permit(&state, body.len()).await?;
    let prepared = prepare(&state, body).await?;
    streaming::respond(&state, permit, prepared, Job::Run, format)
}

/// `POST /v1/modes`: system, modes and statics, no time integration.
pub async fn modes(
    State(state): Shared,
    headers: HeaderMap,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    let format = media::negotiate(headers.get(header::ACCEPT), MODES_FORMATS)?;
    let permit = streaming::wait_for_permit(&state, body.len()).await?;
    let prepared = prepare(&state, body).await?;
    streaming::respond(&state, permit, prepared, Job::Modes, format)
}

/// The answer of `POST /v1/validate?report=body`: the verdict in the body, with 200.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ValidationReport {
    /// Whether the request would run.
    pub valid: bool,
    /// Why not: the problem document `POST /v1/runs` would answer with.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub problem: Option<crate::problem::Problem>,
}

/// `POST /v1/validate`: 204 when the request would run, else the problem (400, 422). With
/// `?report=body` a refusal of the request itself is a 200 carrying the problem
/// ([`ValidationReport`]), for a client checking as its user types (a page whose console
/// would log every 422 as a failed resource); the transport's refusals (413, 415, 503)
/// keep their status.
pub async fn validate(
    State(state): Shared,
    RawQuery(query): RawQuery,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    let report = query
        .as_deref()
        .is_some_and(|q| q.split('&').any(|kv| kv == "report=body"));
    match prepare(&state, body).await {
        Ok(_) if report => Ok(Json(ValidationReport {
            valid: true,
            problem: None,
        })
        .into_response()),
        Ok(_) => Ok(StatusCode::NO_CONTENT.into_response()),
        Err(e @ ApiError::Input(_)) if report => Ok(Json(ValidationReport {
            valid: false,
            problem: Some(e.problem()),
        })
        .into_response()),
        Err(e) => Err(e),
    }
}

/// One embedded example in `GET /v1/examples`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ExampleLink {
    pub name: String,
    pub title: String,
    /// Where its run request is.
    pub href: String,
}

fn example_title(name: &str) -> String {
    match name {
        "excavator-16t-80c" => "16 t excavator of the paper, oil at 80 °C".into(),
        "excavator-16t-90c" => "16 t excavator of the paper, oil at 90 °C".into(),
        other => format!("Embedded example {other}"),
    }
}

/// `GET /v1/examples`.
pub async fn examples() -> Json<Vec<ExampleLink>> {
    Json(
        crate::examples::names()
            .into_iter()
            .map(|name| ExampleLink {
                name: name.to_string(),
                title: example_title(name),
                href: format!("/v1/examples/{name}"),
            })
            .collect(),
    )
}

/// `GET /v1/examples/{name}`: the run request, ready to POST to `/v1/runs`.
pub async fn example(
    name: Result<Path<String>, PathRejection>,
) -> Result<Json<RunRequest>, ApiError> {
    let Path(name) = name?;
    let lookup = name.clone();
    blocking(move || crate::examples::by_name(&lookup))
        .await?
        .map(Json)
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "no example named {name:?}; known: {}",
                crate::examples::names().join(", ")
            ))
        })
}

/// `GET /v1/limits`: the run limits and the transport's.
pub async fn limits(State(state): Shared) -> Json<PublishedLimits> {
    Json(state.config.published())
}

/// Body of `/healthz` and `/readyz`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Health {
    /// `ok` (alive), `ready` (accepting runs).
    pub status: String,
}

/// `GET /healthz`: the process answers.
pub async fn healthz() -> Json<Health> {
    Json(Health {
        status: "ok".into(),
    })
}

/// `GET /readyz`: 503 once a shutdown has begun.
pub async fn readyz(State(state): Shared) -> Result<Json<Health>, ApiError> {
    if state.shutdown.is_unready() {
        return Err(ApiError::ShuttingDown);
    }
    Ok(Json(Health {
        status: "ready".into(),
    }))
}

/// `GET /metrics`: Prometheus text format.
pub async fn metrics(State(state): Shared) -> impl IntoResponse {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        state.metrics.render(),
    )
}

/// `GET /openapi.json`: generated at startup from the Rust types and the live limits.
pub async fn openapi(State(state): Shared) -> impl IntoResponse {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        state.openapi.clone(),
    )
}

/// Fallback: no route matches.
pub async fn not_found(uri: Uri) -> ApiError {
    ApiError::NotFound(format!("no resource at {}", uri.path()))
}

/// The path exists, the method does not.
pub async fn method_not_allowed() -> ApiError {
    ApiError::MethodNotAllowed
}
