//! Excavator assembly: M, F, K by exact linearization (MODEL.md §2-4), statics (§6).
//! PLACEHOLDER — to be written (issue 2).

use super::ExcavatorAssembly;
use crate::error::Violation;
use crate::model::ExcavatorModel;
use crate::system::LinearSystem;

/// Validate and assemble an excavator. `at` is the model's pointer (`/model`).
pub fn assemble(
    model: &ExcavatorModel,
    at: &str,
) -> Result<(LinearSystem, ExcavatorAssembly), Vec<Violation>> {
    let _ = (model, at);
    todo!("issue 2")
}
