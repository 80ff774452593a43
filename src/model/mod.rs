//! Stage 1: the request as typed, validated, SI values.
//!
//! Everything a client sends is described here, with serde (unknown fields refused) and
//! schemars (the JSON Schema and OpenAPI document are generated from these types).
//! Validation returns every violation with its JSON pointer; nothing downstream sees an
//! unvalidated value.

pub mod bounds;
pub mod excavator;
pub mod matrices;
pub mod nonlinear;
pub mod oil;
pub mod request;
#[cfg(test)]
mod schema_roles;
pub mod strict;

pub use excavator::ExcavatorModel;
pub use matrices::MatricesModel;
pub use nonlinear::NonlinearSettings;
pub use request::{
    AllModes, Criteria, DirectMethod, DirectSettings, InitialConditions, Limits, ModeCount,
    ModesSelection, RunRequest, Sampling,
};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The system to analyse: an excavator described member by member, or any linear
/// second-order system given by its matrices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Model {
    /// A hydraulic excavator of the paper's layout (docs/model.md §1-6).
    Excavator(Box<ExcavatorModel>),
    /// M, F, K given directly, for any linear system and for services that already have them.
    Matrices(Box<MatricesModel>),
}

/// Schema transform of a `model` property: the excavator form of [`Model`] only.
pub(crate) fn excavator_only(schema: &mut schemars::Schema) {
    // `{"$ref": Model}` (or a nullable `anyOf` of it): the kind is pinned beside the reference.
    let pin = serde_json::json!({"kind": {"const": "excavator"}});
    match schema
        .get_mut("anyOf")
        .and_then(serde_json::Value::as_array_mut)
    {
        Some(branches) => {
            for b in branches.iter_mut().filter(|b| b.get("$ref").is_some()) {
                b["properties"] = pin.clone();
            }
        }
        None => {
            schema.insert("properties".into(), pin);
        }
    }
}
