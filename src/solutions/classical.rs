//! The paper's classical modal superposition (eq. 18): q = V u, modal equations decoupled
//! by dropping the off-diagonal part of ΦᵀFΦ. Exact only for proportional damping.
//! PLACEHOLDER — issue 3.

use crate::analysis::NormalModes;
use crate::system::LinearSystem;

pub struct ClassicalModal {}

impl ClassicalModal {
    pub fn new(sys: &LinearSystem, modes: &NormalModes, y0: &[f64]) -> ClassicalModal {
        let _ = (sys, modes, y0);
        todo!("issue 3")
    }

    /// The displacements q(t) (n entries) into `out`.
    pub fn displacement_at(&self, t: f64, out: &mut [f64]) {
        let _ = (t, out);
        todo!("issue 3")
    }
}
