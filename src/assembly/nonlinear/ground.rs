//! Unilateral Winkler shoes (docs/model.md §10): each track is a rigid shoe pressing on a
//! foundation that pushes back in proportion to the local penetration and its rate, and
//! never pulls.
//!
//! Across shoe i (local s ∈ [c_i − w/2, c_i + w/2], its bottom h below the L1 mass centre)
//! the penetration below the unloaded ground is linear in s,
//! δ(s) = z_g,i − (z1 + s sin θ1 − h cos θ1) = α + β s,
//! and the force per unit of s is κ·max(0, δ + 2 E_po δ̇) where δ > 0, κ = k_o / w = E_ro L.
//! A linear function over an interval integrates in closed form, so the resultant force N
//! and its first moment S1 = ∫ s dN are exact: no quadrature, and the law is continuous in
//! the state (its derivative jumps where the contact edge crosses a shoe edge).

use crate::assembly::kinematics::Scalar;

/// One shoe's fixed data.
#[derive(Debug, Clone, PartialEq)]
pub struct Shoe {
    /// Centre of the shoe across the tracks, local to L1 (+a near, −a far) [m].
    pub centre_m: f64,
    /// Width w [m].
    pub width_m: f64,
    /// Height of the L1 mass centre above the shoe bottom h [m].
    pub depth_m: f64,
    /// κ = k_o / w [N/m per m of width].
    pub kappa: f64,
    /// 2 E_po [s] (0 without ground damping).
    pub two_e_po: f64,
    /// Height of the unloaded ground surface in the global frame [m].
    pub ground_z_m: f64,
}

/// The closed-form resultants of one shoe.
#[derive(Debug, Clone, Copy)]
pub struct ShoeContact<D> {
    /// Vertical resultant N ≥ 0 [N].
    pub force: D,
    /// ∫ s dN [N·m] (s local across the shoe).
    pub moment_s: D,
}

/// ∫_lo^hi (γ + ε s) ds and ∫_lo^hi s (γ + ε s) ds.
fn linear_integrals<D: Scalar>(gamma: D, eps: D, lo: D, hi: D) -> (D, D) {
    let (lo2, hi2) = (lo * lo, hi * hi);
    let i0 = gamma * (hi - lo) + eps * (hi2 - lo2) * 0.5;
    let i1 = gamma * (hi2 - lo2) * 0.5 + eps * (hi2 * hi - lo2 * lo) * (1.0 / 3.0);
    (i0, i1)
}

/// Restrict [lo, hi] to where a + b s > 0 (a linear function); None when empty. The root is
/// computed only when the function changes sign inside the interval, so b ≠ 0 there.
fn positive_part<D: Scalar>(a: D, b: D, lo: D, hi: D) -> Option<(D, D)> {
    let (fa, fb) = (a + b * lo, a + b * hi);
    match (fa.re() > 0.0, fb.re() > 0.0) {
        (true, true) => Some((lo, hi)),
        (false, false) => None,
        (true, false) => Some((lo, -a / b)),
        (false, true) => Some((-a / b, hi)),
    }
}

impl Shoe {
    /// The foundation's stiffness under the whole shoe, κ w = k_o [N/m].
    pub fn stiffness_n_per_m(&self) -> f64 {
        self.kappa * self.width_m
    }

    /// Shoe edges in local s.
    pub fn edges(&self) -> (f64, f64) {
        (
            self.centre_m - 0.5 * self.width_m,
            self.centre_m + 0.5 * self.width_m,
        )
    }

    /// Penetration coefficients α, β of δ(s) = α + β s at (z1, θ1).
    pub fn penetration<D: Scalar>(&self, z1: D, theta1: D) -> (D, D) {
        let (sin, cos) = theta1.sin_cos();
        (-z1 + cos * self.depth_m + self.ground_z_m, -sin)
    }

    /// The contact resultants at (z1, θ1) and their rates (ż1, θ̇1).
    pub fn contact<D: Scalar>(&self, z1: D, theta1: D, vz: D, w1: D) -> ShoeContact<D> {
        let (sin, cos) = theta1.sin_cos();
        let (alpha, beta) = self.penetration(z1, theta1);
        let (sa, sb) = self.edges();
        let zero = D::from(0.0);
        let none = ShoeContact {
            force: zero,
            moment_s: zero,
        };
        let Some((lo, hi)) = positive_part(alpha, beta, D::from(sa), D::from(sb)) else {
            return none;
        };
        // δ̇(s) = α̇ + β̇ s.
        let alpha_dot = -vz - sin * w1 * self.depth_m;
        let beta_dot = -cos * w1;
        let gamma = alpha + alpha_dot * self.two_e_po;
        let eps = beta + beta_dot * self.two_e_po;
        let Some((lo, hi)) = positive_part(gamma, eps, lo, hi) else {
            return none;
        };
        let (i0, i1) = linear_integrals(gamma, eps, lo, hi);
        ShoeContact {
            force: i0 * self.kappa,
            moment_s: i1 * self.kappa,
        }
    }

    /// Elastic energy stored in the foundation under the shoe, κ/2 ∫ δ₊² ds [J].
    pub fn energy(&self, z1: f64, theta1: f64) -> f64 {
        let (alpha, beta) = self.penetration(z1, theta1);
        let (sa, sb) = self.edges();
        match positive_part(alpha, beta, sa, sb) {
            None => 0.0,
            Some((lo, hi)) => {
                let int = alpha * alpha * (hi - lo)
                    + alpha * beta * (hi * hi - lo * lo)
                    + beta * beta * (hi.powi(3) - lo.powi(3)) / 3.0;
                0.5 * self.kappa * int
            }
        }
    }

    /// Largest penetration over the shoe [m]: positive in contact, minus the clearance of the
    /// lowest point when the shoe has lifted.
    pub fn max_penetration(&self, z1: f64, theta1: f64) -> f64 {
        let (alpha, beta) = self.penetration(z1, theta1);
        let (sa, sb) = self.edges();
        (alpha + beta * sa).max(alpha + beta * sb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shoe() -> Shoe {
        Shoe {
            centre_m: 0.995,
            width_m: 0.5,
            depth_m: 0.5,
            kappa: 8.69e8 / 0.5,
            two_e_po: 0.0,
            ground_z_m: -0.5 + 1e-4,
        }
    }

    /// Midpoint quadrature of the same law, as an independent reference.
    fn quadrature(s: &Shoe, z1: f64, th: f64, vz: f64, w1: f64) -> (f64, f64) {
        let (sa, sb) = s.edges();
        let n = 200_000;
        let ds = (sb - sa) / n as f64;
        let (mut f, mut m) = (0.0, 0.0);
        for k in 0..n {
            let x = sa + (k as f64 + 0.5) * ds;
            let delta = s.ground_z_m - (z1 + x * th.sin() - s.depth_m * th.cos());
            let rate = -(vz + x * th.cos() * w1 + s.depth_m * th.sin() * w1);
            if delta > 0.0 {
                let p = s.kappa * (delta + s.two_e_po * rate).max(0.0);
                f += p * ds;
                m += p * x * ds;
            }
        }
        (f, m)
    }

    #[test]
    fn closed_form_matches_quadrature_in_full_partial_and_no_contact() {
        let mut s = shoe();
        s.two_e_po = 0.01;
        // Full contact, a partly lifted shoe (tilted), a damper-limited one, none.
        for (z1, th, vz, w1) in [
            (0.0, 0.0, 0.0, 0.0),
            (0.0, 3e-4, 0.0, 0.0),
            (1e-5, -2e-4, 0.0, 0.05),
            (2e-5, 1e-4, 0.02, -0.01),
            (5e-4, 0.0, 0.0, 0.0),
        ] {
            let c = s.contact(z1, th, vz, w1);
            let (f, m) = quadrature(&s, z1, th, vz, w1);
            let scale = s.kappa * 1e-4 * s.width_m;
            assert!(
                (c.force - f).abs() <= 1e-6 * scale,
                "{z1} {th}: {} vs {f}",
                c.force
            );
            assert!(
                (c.moment_s - m).abs() <= 1e-6 * scale,
                "{z1} {th}: {} vs {m}",
                c.moment_s
            );
            assert!(c.force >= 0.0);
        }
    }

    #[test]
    fn level_shoe_carries_k_o_times_penetration() {
        let s = shoe();
        let c = s.contact(0.0, 0.0, 0.0, 0.0);
        assert!((c.force - 8.69e8 * 1e-4).abs() < 1e-6 * c.force);
        assert!((c.moment_s - c.force * s.centre_m).abs() < 1e-9 * c.moment_s.abs());
        let e = s.energy(0.0, 0.0);
        assert!((e - 0.5 * 8.69e8 * 1e-8).abs() < 1e-9 * e);
    }
}
