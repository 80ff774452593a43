//! The OpenAPI 3.1 document, generated from the Rust types: schemars (JSON Schema 2020-12,
//! which OpenAPI 3.1 uses as is) describes RunRequest, Event, Problem, Limits and the small
//! response types; this module only adds paths, media types and status codes. `api/` in
//! the repository holds the document for the default limits; a test keeps it current.

use super::handlers::{ExampleLink, Health, ValidationReport};
use super::PublishedLimits;
use crate::events::Event;
use crate::model::RunRequest;
use crate::problem::Problem;
use schemars::generate::SchemaSettings;
use schemars::{JsonSchema, SchemaGenerator};
use serde_json::{json, Map, Value};

const NDJSON: &str = "application/x-ndjson";
const SSE: &str = "text/event-stream";
const JSON: &str = "application/json";
const CSV: &str = "text/csv";
const PROBLEM: &str = super::error::PROBLEM_JSON;

/// The JSON Schema (2020-12) of a run request, as `api/request.schema.json`.
pub fn request_schema() -> Value {
    let generator = SchemaSettings::draft2020_12().into_generator();
    generator.into_root_schema_for::<RunRequest>().to_value()
}

/// Collects component schemas; `schema::<T>()` gives the `$ref` to use in a path.
struct Components {
    generator: SchemaGenerator,
}

impl Components {
    fn new() -> Components {
        let settings = SchemaSettings::draft2020_12().with(|s| {
            s.definitions_path = "/components/schemas".into();
            s.meta_schema = None;
        });
        Components {
            generator: settings.into_generator(),
        }
    }

    fn schema<T: JsonSchema>(&mut self) -> Value {
        self.generator.subschema_for::<T>().to_value()
    }

    fn into_map(mut self) -> Map<String, Value> {
        self.generator.take_definitions(true)
    }
}

fn limits_text(published: &PublishedLimits) -> String {
    let limits = &published.run;
    format!(
        "Limits in force: request bodies up to {} bytes; at most {} samples, {} degrees of \
         freedom and {} direct-method steps per run; simulated span up to {} s with a sample \
         interval of at least {} s; at most {} s of wall-clock time per run (then the stream \
         ends with an `error` event of kind `wall-time`); a sweep's total cost (Σ n³ + \
         samples·n² over its cases) up to {:e}; a run whose estimated peak memory exceeds \
         {} bytes, or whose estimated time exceeds the wall-time limit, is refused before any \
         work (422, problem type `cost`, with the estimate). Transport: {} runs at once, {} run or \
         modes requests waiting for one (at most {} s each, {} bytes of their bodies; 503 beyond), \
         {} connections, \
         headers within {} s, a body within {} s (408), an idle connection closed after {} \
         s, a client that reads nothing for {} s cut off (its run stopped, `stalled`), {} \
         bytes of preparation memory at once (503 when busy). `GET /v1/limits` returns them.",
        limits.max_body_bytes,
        limits.max_samples,
        limits.max_dofs,
        limits.max_steps,
        limits.max_t_end_s,
        limits.min_interval_s,
        limits.max_wall_time_s,
        limits.max_sweep_cost,
        limits.max_run_memory_bytes,
        published.service.max_concurrent_runs,
        published.service.max_queued_runs,
        published.service.max_queue_wait_s,
        published.service.queue_budget_bytes,
        published.service.max_connections,
        published.service.header_read_timeout_s,
        published.service.body_read_timeout_s,
        published.service.keep_alive_timeout_s,
        published.service.stall_timeout_s,
        published.service.preparation_budget_bytes,
    )
}

/// A response with a problem document.
fn problem(description: &str, problem_ref: &Value) -> Value {
    json!({
        "description": description,
        "headers": { "x-request-id": { "$ref": "#/components/headers/RequestId" } },
        "content": { PROBLEM: { "schema": problem_ref } }
    })
}

/// A JSON response.
fn ok_json(description: &str, schema: Value) -> Value {
    json!({
        "description": description,
        "headers": { "x-request-id": { "$ref": "#/components/headers/RequestId" } },
        "content": { JSON: { "schema": schema } }
    })
}

/// The event stream in the media types offered (`csv` for runs only). What each media type
/// carries is said in the response's description: OpenAPI 3.1's Media Type Object has no
/// `description` of its own.
fn stream_response(event_ref: &Value, csv: bool) -> Value {
    let mut content = json!({
        NDJSON: { "schema": event_ref },
        SSE: { "schema": { "type": "string" } },
        JSON: {
            "schema": {
                "type": "object",
                "required": ["events"],
                "properties": { "events": { "type": "array", "items": event_ref } }
            }
        }
    });
    let mut media = String::from(
        "\n\nMedia types: `application/x-ndjson`, one event per line (the default, also for \
         `*/*` or no Accept); `text/event-stream`, server-sent events, `event: <name>` and \
         `data: <event JSON>` per event; `application/json`, the whole stream as one document \
         `{\"events\": [...]}`",
    );
    if csv {
        content[CSV] = json!({ "schema": { "type": "string" } });
        media.push_str(
            "; `text/csv`, the samples: header `t,exact.<coordinate>…,direct.<coordinate>…` \
             (direct columns only when a direct method runs), one row per sample. A run that \
             fails part-way ends the CSV body abnormally (no final chunk); use NDJSON to read \
             the error event",
        );
    }
    media.push('.');
    json!({
        "description": String::from(
            "The event stream: `run`, `system`, `modes`, `static`, then (runs only) \
            one `sample` per output time and the `summary`; a failure part-way ends it with an \
            `error` event (kinds: `integrator`, `step-limit`, `non-finite`, `wall-time`, \
            `analysis`, `shutdown`, `internal`). Each event is sent as soon as it is computed.",
        ) + &media,
        "headers": { "x-request-id": { "$ref": "#/components/headers/RequestId" } },
        "content": content
    })
}

/// A sweep's or a measurement's stream: NDJSON, or one JSON document.
fn study_response(event_ref: &Value, order: &str) -> Value {
    json!({
        "description": format!("The events in order: {order}."),
        "headers": { "x-request-id": { "$ref": "#/components/headers/RequestId" } },
        "content": {
            NDJSON: { "schema": event_ref },
            JSON: { "schema": {
                "type": "object",
                "required": ["events"],
                "properties": { "events": { "type": "array", "items": event_ref } }
            }}
        }
    })
}

/// The OpenAPI document for a server with these limits.
pub fn document(published: &PublishedLimits) -> Value {
    let limits = &published.run;
    let mut c = Components::new();
    let request = c.schema::<RunRequest>();
    let event = c.schema::<Event>();
    let problem_ref = c.schema::<Problem>();
    let limits_ref = c.schema::<PublishedLimits>();
    // The run limits on their own (also the CLI's), part of PublishedLimits.
    let _ = c.schema::<crate::model::Limits>();
    let examples_ref = c.schema::<Vec<ExampleLink>>();
    let health_ref = c.schema::<Health>();
    let report_ref = c.schema::<ValidationReport>();
    let sweep_ref = c.schema::<crate::sweep::SweepRequest>();
    let sweep_event = c.schema::<crate::sweep::SweepEvent>();
    let measure_ref = c.schema::<crate::measure::MeasurementRequest>();
    let measure_event = c.schema::<crate::measure::MeasureEvent>();
    let critical_ref = c.schema::<crate::critical::CriticalRequest>();
    let critical_event = c.schema::<crate::critical::CriticalStreamEvent>();
    let limits_value = serde_json::to_value(published).unwrap_or(Value::Null);
    let limit_text = limits_text(published);

    let body = json!({
        "required": true,
        "description": format!("A run request. {limit_text}"),
        "content": { JSON: { "schema": request } }
    });
    let p = |d: &str| problem(d, &problem_ref);
    let refused = |extra: &[(&str, Value)]| -> Value {
        let mut r = json!({
            "400": p("Malformed JSON: the problem has `line` and `column`."),
            "401": p("API keys are configured and the request has no valid `Authorization: Bearer <key>`."),
            "413": p("The body exceeds `max_body_bytes`."),
            "415": p("The body is not sent as `application/json`."),
            "422": p("The request does not match the schema, is not physically valid, or exceeds a \
                published limit: `errors` lists every violation with its JSON pointer."),
            "503": p("Every run slot is busy (`Retry-After: 1`), the server is shutting down, or \
                an internal error stopped the computation before it started.")
        });
        for (status, value) in extra {
            r[*status] = value.clone();
        }
        r
    };
    let mut busy = p(
        "Every run slot is busy (with `Retry-After: 1`), the server is shutting \
        down, or an internal error stopped the computation before it started.",
    );
    busy["headers"]["Retry-After"] = json!({
        "description": "Seconds to wait before retrying (when every run slot is busy).",
        "schema": { "type": "integer" }
    });
    let not_acceptable = p("No offered media type satisfies `Accept`.");
    let security = json!([{ "bearer": [] }, {}]);

    let paths = json!({
        "/v1/runs": { "post": {
            "operationId": "run",
            "summary": "Run: modes, exact modal and direct solutions, indicators, as a stream",
            "description": format!("Validates the request (refusals are problem documents with \
                a status code, before any stream starts), then streams the events while they are \
                computed. {limit_text}"),
            "security": security,
            "requestBody": body,
            "responses": refused(&[
                ("200", stream_response(&event, true)),
                ("406", not_acceptable.clone()),
                ("503", busy.clone()),
            ])
        }},
        "/v1/modes": { "post": {
            "operationId": "modes",
            "summary": "System, modes and static reactions, no time integration",
            "security": security,
            "requestBody": body,
            "responses": refused(&[
                ("200", stream_response(&event, false)),
                ("406", not_acceptable),
                ("503", busy.clone()),
            ])
        }},
        "/v1/validate": { "post": {
            "operationId": "validate",
            "summary": "Validate a run request without running it",
            "security": security,
            "requestBody": body,
            "parameters": [{
                "name": "report", "in": "query", "required": false,
                "schema": { "type": "string", "enum": ["body"] },
                "description": "`body`: answer 200 with the verdict (and the problem of a refused request) in the body instead of 204 / 400 / 422, for a client checking as its user types."
            }],
            "responses": refused(&[
                ("204", json!({
                    "description": "The request is valid and within the limits.",
                    "headers": { "x-request-id": { "$ref": "#/components/headers/RequestId" } }
                })),
                ("200", ok_json("With `report=body`: whether the request would run, and the problem when not.", report_ref)),
            ])
        }},
        "/v1/sweeps": { "post": {
            "operationId": "sweep",
            "summary": "Parameter sweep: the Cartesian product of values at JSON pointers into a base run",
            "description": format!("Every case is validated before the stream starts. Cases run \
                in parallel on the run slots free at the start; one `case` event per case as it \
                finishes (with its index), then `sweep_summary` with the ranges. At most {} \
                cases. `shard` evaluates every N-th case from I.", limits.max_sweep_cases),
            "security": security,
            "requestBody": { "required": true, "content": { JSON: { "schema": sweep_ref } } },
            "responses": refused(&[
                ("200", study_response(&sweep_event, "`sweep`, `case` × N, `sweep_summary`")),
                ("406", p("No offered media type satisfies `Accept`.")),
                ("503", busy.clone()),
            ])
        }},
        "/v1/measurements": { "post": {
            "operationId": "measure",
            "summary": "Measured run: sensor channels (paper Table 2) back to generalized coordinates",
            "description": "θ0, θ1 by eq. 20, θ2 from c2, θ3…θ5 by inverting the cylinder \
                length functions; cylinder forces from chamber pressures; indicators per \
                coordinate and, with `simulate`, the ratios to a simulation of the same machine. \
                Bad data (no time column, non-increasing time, NaN, unknown channel, a length \
                outside the stroke) is a 422 naming the row and column.",
            "security": security,
            "requestBody": { "required": true, "content": { JSON: { "schema": measure_ref } } },
            "responses": refused(&[
                ("200", study_response(&measure_event, "`measurement`, `sample` × N, `summary`")),
                ("406", p("No offered media type satisfies `Accept`.")),
                ("503", busy.clone()),
            ])
        }},
        "/v1/critical": { "post": {
            "operationId": "critical",
            "summary": "Critical disturbance: the scale of the initial condition at which the far track lifts and the machine tips (nonlinear model)",
            "description": format!("A run request (its `nonlinear` settings, or the defaults), \
                with `coordinate` (whose initial rate the answers are quoted in; default the one \
                with a nonzero rate) and `max_scale` (default {}, at most {}). The scale is \
                bisected to {} % for lift-off and for tipping; each nonlinear run is a `probe` \
                event as it finishes; `critical_summary` gives `lift_off_scale_linear` (the \
                linear closed form), `lift_off_scale`, `tipping_scale` (null when the machine \
                does not tip up to `max_scale`) and the rates they mean. The probes run one \
                after another on one run slot; a client that leaves cancels the study.",
                crate::critical::DEFAULT_MAX_SCALE, crate::critical::MAX_MAX_SCALE,
                crate::critical::PRECISION * 100.0),
            "security": security,
            "requestBody": { "required": true, "content": { JSON: { "schema": critical_ref } } },
            "responses": refused(&[
                ("200", study_response(&critical_event, "`critical`, `probe` × N, `critical_summary`")),
                ("406", p("No offered media type satisfies `Accept`.")),
                ("503", busy.clone()),
            ])
        }},
        "/v1/examples": { "get": {
            "operationId": "listExamples",
            "summary": "The embedded example requests",
            "security": security,
            "responses": {
                "200": ok_json("Name, title and link of each example.", examples_ref),
                "401": p("API keys are configured and none was sent."),
            }
        }},
        "/v1/examples/{name}": { "get": {
            "operationId": "getExample",
            "summary": "One embedded example: a run request ready for POST /v1/runs",
            "security": security,
            "parameters": [{
                "name": "name", "in": "path", "required": true,
                "schema": { "type": "string" },
                "description": "An example's name from GET /v1/examples."
            }],
            "responses": {
                "200": ok_json("The run request.", c.schema::<RunRequest>()),
                "400": p("The name cannot be decoded."),
                "401": p("API keys are configured and none was sent."),
                "404": p("No example of that name."),
                "503": p("An internal error stopped the lookup."),
            }
        }},
        "/v1/limits": { "get": {
            "operationId": "limits",
            "summary": "The limits in force",
            "description": limit_text,
            "security": security,
            "responses": {
                "200": ok_json("The limits.", limits_ref),
                "401": p("API keys are configured and none was sent."),
            }
        }},
        "/openapi.json": { "get": {
            "operationId": "openapi",
            "summary": "This document (with the server's limits)",
            "responses": { "200": ok_json("OpenAPI 3.1.", json!({ "type": "object" })) }
        }},
        "/healthz": { "get": {
            "operationId": "healthz",
            "summary": "Liveness",
            "responses": { "200": ok_json("The process answers.", health_ref.clone()) }
        }},
        "/readyz": { "get": {
            "operationId": "readyz",
            "summary": "Readiness: 503 once a shutdown has begun",
            "responses": {
                "200": ok_json("Accepting runs.", health_ref),
                "503": p("Shutting down."),
            }
        }},
        "/metrics": { "get": {
            "operationId": "metrics",
            "summary": "Prometheus metrics",
            "responses": { "200": {
                "description": "Requests by route and status, runs in flight and by outcome, \
                    run durations, samples streamed, runs refused for capacity.",
                "content": { "text/plain": { "schema": { "type": "string" } } }
            }}
        }}
    });

    json!({
        "openapi": "3.1.0",
        "jsonSchemaDialect": "https://json-schema.org/draft/2020-12/schema",
        "info": {
            "title": "excavator-dyn",
            "version": env!("CARGO_PKG_VERSION"),
            "summary": "How a hydraulic excavator oscillates and how close it comes to tipping.",
            "description": format!("M·q̈ + F·q̇ + K·q = 0 solved by an exact modal method and \
                cross-checked by an implicit integrator, streamed as events. Contract version \
                {}. Errors are RFC 9457 problem documents (`application/problem+json`). Every \
                response carries `x-request-id`. {limit_text}", crate::SCHEMA_VERSION),
            "license": { "name": "MIT", "identifier": "MIT" }
        },
        "x-limits": limits_value,
        "paths": paths,
        "components": {
            "schemas": c.into_map(),
            "headers": {
                "RequestId": {
                    "description": "The request's `x-request-id`, or one generated for it.",
                    "schema": { "type": "string" }
                }
            },
            "securitySchemes": {
                "bearer": {
                    "type": "http",
                    "scheme": "bearer",
                    "description": "Required on /v1/* only when the server has API keys."
                }
            }
        }
    })
}
