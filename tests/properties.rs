//! Property tests over random valid machines (the default machine with its masses,
//! inertias, pose, ground and oil drawn from ranges around their values): the assembled M
//! is symmetric positive definite, the exact solution's energy never increases, and the
//! direct solution agrees with the exact one within what the requested tolerance promises.

mod common;

use common::run_request;
use excavator_dyn::analysis;
use excavator_dyn::assembly;
use excavator_dyn::events::Event;
use excavator_dyn::examples::default_request;
use excavator_dyn::model::{DirectMethod, Limits, Model, RunRequest};
use excavator_dyn::solutions::exact::ExactSolution;
use proptest::prelude::*;

fn machine(
    mass_scale: [f64; 5],
    inertia_scale: f64,
    pose: (f64, f64, f64),
    ground: f64,
    temperature_c: f64,
) -> RunRequest {
    let mut req = default_request(temperature_c);
    if let Model::Excavator(m) = &mut req.model {
        for (member, s) in m.members.iter_mut().zip(mass_scale) {
            member.mass_kg *= s;
            member.j_y_kg_m2 *= inertia_scale;
            if let Some(j) = member.j_z_kg_m2.as_mut() {
                *j *= inertia_scale;
            }
        }
        m.pose_deg.theta3 = pose.0;
        m.pose_deg.theta4 = pose.1;
        m.pose_deg.theta5 = pose.2;
        if let Some(e) = m.support.reaction_modulus_n_per_m3.as_mut() {
            *e = ground;
        }
    }
    req
}

prop_compose! {
    fn machines()(
        mass_scale in prop::array::uniform5(0.7f64..1.3),
        inertia_scale in 0.5f64..2.0,
        // Inside the default's joint ranges (docs/model.md §9.6), away from the ends.
        boom in 0.0f64..50.0,
        stick in -20.0f64..-1.0,
        bucket in -150.0f64..-90.0,
        // Medium-dense sand to concrete (Bowles: 10 … 550 MN/m³).
        ground in 1.0e7f64..6.0e8,
        temperature_c in 60.0f64..100.0,
    ) -> RunRequest {
        machine(mass_scale, inertia_scale, (boom, stick, bucket), ground, temperature_c)
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    #[test]
    fn mass_matrix_is_symmetric_positive_definite(req in machines()) {
        let a = assembly::assemble(&req.model, &Limits::default());
        // A drawn pose can put a cylinder outside its stroke: that is an input error, not
        // a property violation.
        prop_assume!(a.is_ok());
        let m = a.unwrap().system.m;
        let asym = (&m - m.transpose()).amax();
        prop_assert!(asym <= 1e-12 * m.amax(), "asymmetry {asym}");
        prop_assert!(m.clone().cholesky().is_some(), "M not positive definite");
    }

    #[test]
    fn exact_energy_never_increases(req in machines()) {
        let a = assembly::assemble(&req.model, &Limits::default());
        prop_assume!(a.is_ok());
        let sys = a.unwrap().system;
        let y0 = req.initial_state(&sys.coordinates).expect("valid initial state");
        let modes = analysis::complex_modes(&sys).expect("eigen-decomposition");
        let mut exact = ExactSolution::new(&sys, &modes, &y0, 1e5).expect("exact solution");
        let n = sys.dofs();
        let energy = |y: &[f64]| {
            let q = nalgebra::DVector::from_column_slice(&y[..n]);
            let v = nalgebra::DVector::from_column_slice(&y[n..]);
            0.5 * v.dot(&(&sys.m * &v)) + 0.5 * q.dot(&(&sys.k * &q))
        };
        let e0 = energy(&y0);
        let mut last = e0;
        let mut y = vec![0.0; 2 * n];
        for k in 1..=400 {
            let t = k as f64 * 0.005;
            exact.state_at(t, &mut y);
            let e = energy(&y);
            // dE/dt = −q̇ᵀ F q̇ ≤ 0 with F positive semi-definite; 1e-9 of E0 for rounding.
            prop_assert!(e <= last + 1e-9 * e0.abs(), "E rose from {last} to {e} at t = {t}");
            last = e;
        }
        prop_assert!(last < e0, "a damped machine loses energy");
    }

    #[test]
    fn direct_agrees_with_exact_within_the_requested_tolerance(req in machines()) {
        let mut req = req;
        req.sampling.t_end_s = 2.0;
        req.direct.method = DirectMethod::Bdf;
        req.direct.rtol = 1e-9;
        req.direct.atol = 1e-11;
        prop_assume!(assembly::assemble(&req.model, &Limits::default()).is_ok());
        let (events, _) = run_request(req);
        let Some(Event::Summary(s)) = events.last() else {
            return Err(TestCaseError::fail("no summary"));
        };
        let d = s.crosscheck.as_ref().expect("bdf ran").max_rel_diff;
        // rtol 1e-9 bounds the local error; over 2 s the global one stays within 10³ × rtol.
        prop_assert!(d <= 1e-6, "direct vs exact {d}");
    }
}
