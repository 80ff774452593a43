//! The excavator description (MODEL.md §1-6). PLACEHOLDER — to be written (issue 2).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// An excavator of the paper's layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExcavatorModel {}
