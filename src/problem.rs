//! RFC 9457 problem documents for refused requests, shared by the CLI (stderr) and the
//! HTTP service (`application/problem+json`).

use crate::error::{InputError, Violation};
use schemars::JsonSchema;
use serde::Serialize;

/// Base of the `type` URIs; each problem kind has a stable fragment.
pub const TYPE_BASE: &str = "https://excavator-dyn.dev/problems/";

/// An RFC 9457 problem document with the violations as `errors`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Problem {
    #[serde(rename = "type")]
    pub type_uri: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// Every violation: JSON pointer into the request and the reason.
    pub errors: Vec<Violation>,
    /// Line and column of a syntax error in the body.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub column: Option<usize>,
    /// What the refused run was estimated to need, with the limits (problem type `cost`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimate: Option<crate::budget::Estimate>,
}

impl Problem {
    pub fn new(status: u16, kind: &str, title: &str, detail: impl Into<String>) -> Problem {
        Problem {
            type_uri: format!("{TYPE_BASE}{kind}"),
            title: title.to_string(),
            status,
            detail: detail.into(),
            errors: Vec::new(),
            line: None,
            column: None,
            estimate: None,
        }
    }

    pub fn with_errors(mut self, errors: Vec<Violation>) -> Problem {
        self.errors = errors;
        self
    }
}

impl From<&InputError> for Problem {
    fn from(e: &InputError) -> Problem {
        let summary = |v: &[Violation]| {
            v.iter()
                .map(|v| {
                    if v.pointer.is_empty() {
                        v.detail.clone()
                    } else {
                        format!("{}: {}", v.pointer, v.detail)
                    }
                })
                .collect::<Vec<_>>()
                .join("; ")
        };
        match e {
            InputError::Malformed {
                line,
                column,
                message,
            } => {
                let mut p = Problem::new(
                    400,
                    "malformed-json",
                    "Malformed JSON",
                    format!("line {line}, column {column}: {message}"),
                )
                .with_errors(e.violations());
                p.line = Some(*line);
                p.column = Some(*column);
                p
            }
            InputError::Schema(v) => Problem::new(
                422,
                "schema",
                "The request does not match the schema",
                summary(v),
            )
            .with_errors(v.clone()),
            InputError::Invalid(v) => Problem::new(
                422,
                "invalid",
                "The request is not physically valid",
                summary(v),
            )
            .with_errors(v.clone()),
            InputError::Limit(v) => {
                Problem::new(422, "limit", "A published limit is exceeded", summary(v))
                    .with_errors(v.clone())
            }
            InputError::Cost {
                violations,
                estimate,
            } => {
                let mut p = Problem::new(
                    422,
                    "cost",
                    "The run would cost more than a published limit allows",
                    summary(violations),
                )
                .with_errors(violations.clone());
                p.estimate = Some((**estimate).clone());
                p
            }
        }
    }
}
