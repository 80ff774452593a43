//! Solutions against independent references: closed forms of the single oscillator, a
//! matrix exponential computed here (nalgebra `exp` of A t, A built with an explicit
//! inverse, not through the crate), and the methods against each other.

mod common;

use common::chain6;
use excavator_dyn::analysis::{self, ModeKind};
use excavator_dyn::model::{DirectMethod, DirectSettings, Sampling};
use excavator_dyn::solutions::classical::ClassicalModal;
use excavator_dyn::solutions::direct::{self, DirectStats};
use excavator_dyn::solutions::exact::{ExactMethod, ExactSolution};
use excavator_dyn::solutions::SolveError;
use excavator_dyn::system::LinearSystem;
use nalgebra::{DMatrix, DVector};
use std::ops::ControlFlow;

/// Condition-number threshold for the exact method in these tests: the modal coordinates
/// lose about log10 κ digits, so κ ≤ 1e4 keeps the promised 1e-10 with margin.
const MAX_CONDITION: f64 = 1e4;

fn system(m: &[f64], f: &[f64], k: &[f64]) -> LinearSystem {
    let n = (m.len() as f64).sqrt() as usize;
    LinearSystem {
        sparse: None,
        coordinates: (0..n).map(|i| format!("q{i}")).collect(),
        m: DMatrix::from_row_slice(n, n, m),
        f: DMatrix::from_row_slice(n, n, f),
        k: DMatrix::from_row_slice(n, n, k),
    }
}

fn sdof(m: f64, c: f64, k: f64) -> LinearSystem {
    system(&[m], &[c], &[k])
}

fn chain6_y0() -> Vec<f64> {
    let mut y0 = vec![0.0; 12];
    y0[0] = 0.01;
    y0[6 + 3] = -2.0;
    y0
}

/// A built independently of the crate: explicit inverse of M.
fn reference_state_matrix(sys: &LinearSystem) -> DMatrix<f64> {
    let n = sys.dofs();
    let minv = sys.m.clone().try_inverse().expect("test M is invertible");
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    a.view_mut((0, n), (n, n)).fill_with_identity();
    a.view_mut((n, 0), (n, n)).copy_from(&(-&minv * &sys.k));
    a.view_mut((n, n), (n, n)).copy_from(&(-&minv * &sys.f));
    a
}

fn reference_state(a: &DMatrix<f64>, y0: &[f64], t: f64) -> DVector<f64> {
    (a * t).exp() * DVector::from_column_slice(y0)
}

/// max_t,i |q_i − q_ref,i| / max_t,i |q_ref,i| over the displacement half (first n of 2n
/// entries per sample, or all n entries for displacement-only rows).
fn rel_error(samples: &[Vec<f64>], reference: &[Vec<f64>], n: usize) -> f64 {
    assert_eq!(samples.len(), reference.len(), "sample count");
    let scale = reference
        .iter()
        .flat_map(|r| r[..n].iter())
        .fold(0.0_f64, |a, v| a.max(v.abs()));
    let err = samples
        .iter()
        .zip(reference)
        .flat_map(|(s, r)| s[..n].iter().zip(&r[..n]).map(|(a, b)| (a - b).abs()))
        .fold(0.0_f64, f64::max);
    err / scale
}

fn exact_samples(
    sys: &LinearSystem,
    y0: &[f64],
    sampling: &Sampling,
) -> (ExactMethod, Vec<Vec<f64>>) {
    let modes = analysis::complex_modes(sys).expect("complex modes");
    let mut exact = ExactSolution::new(sys, &modes, y0, MAX_CONDITION).expect("exact solution");
    let mut out = Vec::new();
    for k in 0..sampling.count() {
        let mut y = vec![0.0; y0.len()];
        exact.state_at(sampling.time(k), &mut y);
        out.push(y);
    }
    (exact.method(), out)
}

fn run_direct(
    sys: &LinearSystem,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
) -> Result<(DirectStats, Vec<Vec<f64>>), SolveError> {
    let mut samples = Vec::new();
    let mut times = Vec::new();
    let stats = direct::integrate(sys, y0, settings, sampling, max_steps, &mut |k, t, y| {
        assert_eq!(k, samples.len(), "samples arrive in order");
        times.push(t);
        samples.push(y.to_vec());
        ControlFlow::Continue(())
    })?;
    for (k, t) in times.iter().enumerate() {
        assert!((t - sampling.time(k)).abs() <= 1e-12, "sample {k} at {t}");
    }
    Ok((stats, samples))
}

fn settings(method: DirectMethod, rtol: f64, atol: f64) -> DirectSettings {
    DirectSettings {
        method,
        rtol,
        atol,
        ..DirectSettings::default()
    }
}

/// Closed-form q(t) of m q̈ + c q̇ + k q = 0 (under-, critically and over-damped).
fn sdof_closed_form(m: f64, c: f64, k: f64, q0: f64, v0: f64, t: f64) -> f64 {
    let omega = (k / m).sqrt();
    let zeta = c / (2.0 * (k * m).sqrt());
    if (zeta - 1.0).abs() < 1e-15 {
        (-omega * t).exp() * (q0 + (v0 + omega * q0) * t)
    } else if zeta < 1.0 {
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        (-zeta * omega * t).exp()
            * (q0 * (wd * t).cos() + (v0 + zeta * omega * q0) / wd * (wd * t).sin())
    } else {
        let s = omega * (zeta * zeta - 1.0).sqrt();
        let (r1, r2) = (-zeta * omega + s, -zeta * omega - s);
        ((v0 - r2 * q0) * (r1 * t).exp() - (v0 - r1 * q0) * (r2 * t).exp()) / (r1 - r2)
    }
}

#[test]
fn single_oscillator_exact_matches_closed_form() {
    // ω = 5 rad/s; ζ = 0.05 (under), 1 (critical: defective, needs the fallback), 2.5 (over).
    let (m, k): (f64, f64) = (2.0, 50.0);
    let sampling = Sampling {
        t_end_s: 10.0,
        interval_s: 0.005,
    };
    let (q0, v0) = (0.3, -1.0);
    for (zeta, expect_method) in [
        (0.05, ExactMethod::ComplexModes),
        (1.0, ExactMethod::MatrixExponential),
        (2.5, ExactMethod::ComplexModes),
    ] {
        let c = 2.0 * zeta * (k * m).sqrt();
        let sys = sdof(m, c, k);
        let (method, got) = exact_samples(&sys, &[q0, v0], &sampling);
        let reference: Vec<Vec<f64>> = (0..sampling.count())
            .map(|i| vec![sdof_closed_form(m, c, k, q0, v0, sampling.time(i))])
            .collect();
        let err = rel_error(&got, &reference, 1);
        println!("zeta {zeta}: {method:?}, relative error {err:.2e}");
        assert_eq!(method, expect_method, "zeta {zeta}");
        // 1e-10: the exact method is exact up to rounding (≈1e-14 here) and the fallback's
        // propagation by e^{AΔt} accumulates 2000 products.
        assert!(err <= 1e-10, "zeta {zeta}: relative error {err:e}");
    }
}

#[test]
fn single_oscillator_complex_modes_are_the_textbook_eigenvalues() {
    let (m, k, zeta): (f64, f64, f64) = (2.0, 50.0, 0.05);
    let omega = (k / m).sqrt();
    let sys = sdof(m, 2.0 * zeta * omega * m, k);
    let modes = analysis::complex_modes(&sys).unwrap();
    assert_eq!(modes.modes.len(), 1, "one conjugate pair reported once");
    let mode = &modes.modes[0];
    // 1e-12: a 2×2 eigenvalue problem is solved to rounding.
    assert!((mode.re + zeta * omega).abs() <= 1e-12 * omega);
    assert!((mode.im - omega * (1.0 - zeta * zeta).sqrt()).abs() <= 1e-12 * omega);
    assert!((mode.damping_ratio - zeta).abs() <= 1e-12);
    assert!((mode.frequency_hz - omega / (2.0 * std::f64::consts::PI)).abs() <= 1e-12);
    assert!((mode.time_constant_s.unwrap() - 1.0 / (zeta * omega)).abs() <= 1e-9);
    assert_eq!(mode.kind, ModeKind::Underdamped);
    // A single coordinate: its shape is trivially real.
    assert!(mode.complexity <= 1e-12, "complexity {}", mode.complexity);

    let over = analysis::complex_modes(&sdof(m, 2.0 * 2.5 * omega * m, k)).unwrap();
    assert_eq!(over.modes.len(), 2, "two real eigenvalues");
    assert!(over
        .modes
        .iter()
        .all(|md| md.kind == ModeKind::Overdamped && md.period_s.is_none()));
    // Ascending frequency.
    assert!(over.modes[0].frequency_hz < over.modes[1].frequency_hz);
}

fn two_dof_nonproportional() -> LinearSystem {
    system(
        &[3.0, 0.4, 0.4, 1.0],
        &[4.0, -0.5, -0.5, 0.1],
        &[600.0, -200.0, -200.0, 250.0],
    )
}

#[test]
fn two_dof_nonproportional_exact_matches_matrix_exponential() {
    let sys = two_dof_nonproportional();
    let y0 = [0.02, -0.01, 0.0, 1.5];
    let modes = analysis::complex_modes(&sys).unwrap();
    // Identity check: ‖A V − V Λ‖ at rounding level (unit-norm columns).
    let a = reference_state_matrix(&sys);
    let ac = a.map(|v| num_complex::Complex64::new(v, 0.0));
    let residual =
        (&ac * &modes.vectors - &modes.vectors * DMatrix::from_diagonal(&modes.eigenvalues)).norm();
    assert!(residual <= 1e-11 * a.norm(), "eigen residual {residual:e}");

    let sampling = Sampling {
        t_end_s: 10.0,
        interval_s: 0.05,
    };
    let (method, got) = exact_samples(&sys, &y0, &sampling);
    assert_eq!(method, ExactMethod::ComplexModes);
    let reference: Vec<Vec<f64>> = (0..sampling.count())
        .map(|i| {
            reference_state(&a, &y0, sampling.time(i))
                .as_slice()
                .to_vec()
        })
        .collect();
    let err_q = rel_error(&got, &reference, 2);
    let vel = |rows: &[Vec<f64>]| rows.iter().map(|r| r[2..].to_vec()).collect::<Vec<_>>();
    let err_v = rel_error(&vel(&got), &vel(&reference), 2);
    println!(
        "2-DOF exact vs expm: q {err_q:.2e}, v {err_v:.2e}, cond {:.2e}",
        modes.condition_number
    );
    // 1e-10: both are exact up to rounding; expm (Padé 13) is good to ~1e-14 here.
    assert!(err_q <= 1e-10 && err_v <= 1e-10, "q {err_q:e}, v {err_v:e}");
    // Non-proportional damping makes the displacement shapes complex.
    assert!(modes.modes.iter().any(|md| md.complexity > 1e-4));
}

#[test]
fn exact_fallback_agrees_with_modal_superposition_out_of_order() {
    // Forcing the fallback (max_condition below 1) on a well-conditioned system, and asking
    // for times out of order, must give the modal answer: the cache is an optimisation only.
    let sys = two_dof_nonproportional();
    let y0 = [0.02, -0.01, 0.0, 1.5];
    let modes = analysis::complex_modes(&sys).unwrap();
    let mut modal = ExactSolution::new(&sys, &modes, &y0, 1e12).unwrap();
    let mut expo = ExactSolution::new(&sys, &modes, &y0, 0.5).unwrap();
    assert_eq!(modal.method(), ExactMethod::ComplexModes);
    assert_eq!(expo.method(), ExactMethod::MatrixExponential);
    let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
    let mut worst = 0.0_f64;
    for t in [0.0, 0.5, 1.0, 1.5, 0.25, 3.0, 3.0, 2.0, 7.5, 7.75, 8.0] {
        modal.state_at(t, &mut a);
        expo.state_at(t, &mut b);
        for i in 0..4 {
            worst = worst.max((a[i] - b[i]).abs());
        }
    }
    // 1e-12 absolute on a state of size ~0.1: rounding only.
    assert!(worst <= 1e-12, "{worst:e}");
}

#[test]
fn normal_modes_are_mass_normalized_eigenvectors() {
    let sys = chain6();
    let nm = analysis::normal_modes(&sys).unwrap();
    let phi = &nm.shapes;
    let n = sys.dofs();
    let orth = (phi.transpose() * &sys.m * phi - DMatrix::identity(n, n)).norm();
    let lam = DMatrix::from_diagonal(&DVector::from_iterator(
        n,
        nm.modes.iter().map(|m| m.omega_squared),
    ));
    let resid = (&sys.k * phi - &sys.m * phi * lam).norm() / sys.k.norm();
    // Rounding-level identities.
    assert!(orth <= 1e-12, "ΦᵀMΦ − I: {orth:e}");
    assert!(resid <= 1e-12, "KΦ − MΦΛ: {resid:e}");
    assert!(nm
        .modes
        .windows(2)
        .all(|w| w[0].omega_squared <= w[1].omega_squared));
    assert!(!nm.k_indefinite);
    assert!(nm.nonproportionality > 0.01, "{}", nm.nonproportionality);
}

#[test]
fn classical_modal_is_exact_only_for_proportional_damping() {
    let m = [3.0, 0.4, 0.4, 1.0];
    let k = [600.0, -200.0, -200.0, 250.0];
    // Rayleigh damping F = 0.3 M + 0.004 K: proportional.
    let f: Vec<f64> = m.iter().zip(&k).map(|(m, k)| 0.3 * m + 0.004 * k).collect();
    let y0 = [0.02, -0.01, 0.0, 1.5];
    let sampling = Sampling {
        t_end_s: 10.0,
        interval_s: 0.01,
    };
    let mut errors = Vec::new();
    for sys in [system(&m, &f, &k), two_dof_nonproportional()] {
        let nm = analysis::normal_modes(&sys).unwrap();
        let classical = ClassicalModal::new(&sys, &nm, &y0);
        let (_, exact) = exact_samples(&sys, &y0, &sampling);
        let got: Vec<Vec<f64>> = (0..sampling.count())
            .map(|i| {
                let mut q = vec![0.0; 2];
                classical.displacement_at(sampling.time(i), &mut q);
                q
            })
            .collect();
        errors.push((nm.nonproportionality, rel_error(&got, &exact, 2)));
    }
    println!("classical vs exact (nonproportionality, error): {errors:?}");
    // Proportional: the decoupling is exact, only rounding remains.
    assert!(
        errors[0].0 <= 1e-12 && errors[0].1 <= 1e-10,
        "{:?}",
        errors[0]
    );
    // Non-proportional: dropping the off-diagonal of ΦᵀFΦ changes the answer visibly.
    assert!(errors[1].0 > 0.05 && errors[1].1 > 1e-3, "{:?}", errors[1]);
}

#[test]
fn classical_modal_closed_forms_cover_all_damping_regimes() {
    // A single DOF is always "proportional": classical must equal the closed form for
    // under-, critically and over-damped motion, and for ω² < 0 (exponential growth).
    let (m, k): (f64, f64) = (2.0, 50.0);
    for zeta in [0.05, 1.0, 2.5] {
        let c = 2.0 * zeta * (k * m).sqrt();
        let sys = sdof(m, c, k);
        let cm = ClassicalModal::new(&sys, &analysis::normal_modes(&sys).unwrap(), &[0.3, -1.0]);
        for t in [0.0, 0.1, 1.0, 3.0, 9.0] {
            let mut q = [0.0];
            cm.displacement_at(t, &mut q);
            let r = sdof_closed_form(m, c, k, 0.3, -1.0, t);
            assert!(
                (q[0] - r).abs() <= 1e-12,
                "zeta {zeta}, t {t}: {} vs {r}",
                q[0]
            );
        }
    }
    let sys = sdof(1.0, 0.5, -4.0);
    let nm = analysis::normal_modes(&sys).unwrap();
    assert!(nm.k_indefinite);
    let cm = ClassicalModal::new(&sys, &nm, &[0.1, 0.0]);
    let a = reference_state_matrix(&sys);
    for t in [0.5, 2.0, 5.0] {
        let mut q = [0.0];
        cm.displacement_at(t, &mut q);
        let r = reference_state(&a, &[0.1, 0.0], t)[0];
        assert!(
            (q[0] - r).abs() <= 1e-10 * r.abs(),
            "t {t}: {} vs {r}",
            q[0]
        );
    }
}

/// max over the grid of |q_grid − q_closed| / (the largest |q_closed| up to that sample),
/// `q_grid` from [`ClassicalModal::displacement_on_grid`] at `times` in order, `q_closed`
/// from the closed form at each time alone.
fn grid_vs_closed_form(cm: &mut ClassicalModal, n: usize, times: &[f64]) -> f64 {
    let (mut q, mut r) = (vec![0.0; n], vec![0.0; n]);
    let mut envelope = 0.0_f64;
    let mut worst = 0.0_f64;
    for &t in times {
        cm.displacement_on_grid(t, &mut q);
        cm.displacement_at(t, &mut r);
        envelope = r.iter().fold(envelope, |a, v| a.max(v.abs()));
        for (a, b) in q.iter().zip(&r) {
            worst = worst.max((a - b).abs() / envelope);
        }
    }
    worst
}

#[test]
fn classical_modal_recurrence_on_a_grid_matches_the_closed_form() {
    // Every regime of the single oscillator (under-, critically, over-damped, ω² < 0), the
    // paper's 2-DOF non-proportional case, and the 6-DOF chain: 4001 samples each, so that
    // the transition-matrix recurrence runs through many re-anchoring periods.
    let (m, k): (f64, f64) = (2.0, 50.0);
    let mut cases: Vec<(LinearSystem, Vec<f64>)> = [0.05, 1.0, 2.5, 40.0]
        .iter()
        .map(|zeta| (sdof(m, 2.0 * zeta * (k * m).sqrt(), k), vec![0.3, -1.0]))
        .collect();
    cases.push((sdof(1.0, 0.5, -4.0), vec![0.1, 0.0]));
    cases.push((two_dof_nonproportional(), vec![0.02, -0.01, 0.0, 1.5]));
    cases.push((chain6(), chain6_y0()));
    let uniform: Vec<f64> = (0..4001).map(|i| i as f64 * 0.0025).collect();
    for (sys, y0) in &cases {
        let n = sys.dofs();
        let nm = analysis::normal_modes(sys).unwrap();
        let mut cm = ClassicalModal::new(sys, &nm, y0);
        let err = grid_vs_closed_form(&mut cm, n, &uniform);
        assert!(err <= 1e-12, "{n} DOF, F {:?}: {err:e}", sys.f);
        // The same object on another grid, backwards and uneven: closed form again.
        let uneven = [7.0, 0.5, 0.6, 0.75, 3.0, 3.001, 3.002, 3.003];
        let err = grid_vs_closed_form(&mut cm, n, &uneven);
        assert!(err <= 1e-12, "{n} DOF uneven: {err:e}");
    }
    // Under-damped: the recurrence really ran (the grid differs from the closed form in
    // rounding somewhere), so the bound above is a test of it.
    let sys = &cases[0].0;
    let mut cm = ClassicalModal::new(sys, &analysis::normal_modes(sys).unwrap(), &cases[0].1);
    assert!(grid_vs_closed_form(&mut cm, 1, &uniform) > 0.0);
}

#[test]
fn direct_methods_match_exact_within_their_tolerance() {
    let sys = chain6();
    let y0 = chain6_y0();
    let sampling = Sampling {
        t_end_s: 10.0,
        interval_s: 0.005,
    };
    let (_, exact) = exact_samples(&sys, &y0, &sampling);
    for (method, rtol, atol, bound) in [
        // rtol 1e-10: global error ≈ 1e-8 … 1e-7 of max|q|; promise 1e-6.
        (DirectMethod::Bdf, 1e-10, 1e-12, 1e-6),
        (DirectMethod::TrBdf2, 1e-10, 1e-12, 1e-6),
        (DirectMethod::Esdirk34, 1e-10, 1e-12, 1e-6),
        // rtol 1e-8 (the default): the cross-check criterion of docs/model.md §7 is 1e-5.
        (DirectMethod::Bdf, 1e-8, 1e-10, 1e-5),
    ] {
        let started = std::time::Instant::now();
        let (stats, got) = run_direct(
            &sys,
            &y0,
            &settings(method, rtol, atol),
            &sampling,
            1_000_000,
        )
        .unwrap();
        let err = rel_error(&got, &exact, sys.dofs());
        println!(
            "{} rtol {rtol:e}: error {err:.2e}, {} steps, {} factorizations, {} rhs, {:.1} ms",
            stats.method,
            stats.steps,
            stats.factorizations,
            stats.rhs_evaluations,
            started.elapsed().as_secs_f64() * 1e3
        );
        assert!(
            err <= bound,
            "{} rtol {rtol:e}: {err:e} > {bound:e}",
            stats.method
        );
        assert_eq!(stats.max_steps, 1_000_000);
        assert_eq!(stats.linear_solver, "dense-nalgebra-lu");
        assert!(stats.steps > 0 && stats.factorizations > 0 && stats.rhs_evaluations > 0);
        // The Jacobian is constant: it should be evaluated a handful of times, not per step.
        assert!(
            stats.jacobian_evaluations <= 5,
            "{} Jacobian evaluations",
            stats.jacobian_evaluations
        );
    }
}

#[test]
fn twelve_states_beyond_the_default_step_limit() {
    // diffsol 0.19 stops at 5000 steps by default; BDF at the default rtol 1e-8 needs about
    // 10 000 for 20 s of this chain. The limit passed in must be the one in force.
    let sys = chain6();
    let y0 = chain6_y0();
    let sampling = Sampling {
        t_end_s: 20.0,
        interval_s: 0.01,
    };
    let s = settings(DirectMethod::Bdf, 1e-8, 1e-10);
    let (stats, got) = run_direct(&sys, &y0, &s, &sampling, 100_000).unwrap();
    println!("bdf 20 s rtol 1e-8: {} steps", stats.steps);
    assert!(
        stats.steps > 5000,
        "only {} steps: the case does not test the limit",
        stats.steps
    );
    assert_eq!(got.len(), sampling.count());
    let (_, exact) = exact_samples(&sys, &y0, &sampling);
    let err = rel_error(&got, &exact, sys.dofs());
    assert!(err <= 1e-5, "{err:e}");
    // With diffsol's default limit the same run would stop early.
    let r = run_direct(&sys, &y0, &s, &sampling, 5000);
    assert!(
        matches!(r, Err(SolveError::StepLimit { limit: 5000, .. })),
        "{r:?}"
    );
}

#[test]
fn step_limit_is_reported() {
    let sys = chain6();
    let sampling = Sampling::default();
    for method in [
        DirectMethod::Bdf,
        DirectMethod::Esdirk34,
        DirectMethod::GeneralizedAlpha,
    ] {
        let r = run_direct(
            &sys,
            &chain6_y0(),
            &settings(method, 1e-8, 1e-10),
            &sampling,
            20,
        );
        match r {
            Err(SolveError::StepLimit { limit, t }) => {
                assert_eq!(limit, 20);
                assert!(t > 0.0 && t < sampling.t_end_s, "{method:?} stopped at {t}");
            }
            other => panic!("{method:?}: expected StepLimit, got {other:?}"),
        }
    }
}

#[test]
fn break_from_on_sample_stops_the_run() {
    let sys = chain6();
    let sampling = Sampling::default();
    for method in [
        DirectMethod::Bdf,
        DirectMethod::TrBdf2,
        DirectMethod::GeneralizedAlpha,
    ] {
        let mut seen = 0;
        let r = direct::integrate(
            &sys,
            &chain6_y0(),
            &settings(method, 1e-8, 1e-10),
            &sampling,
            100_000,
            &mut |k, _, _| {
                seen += 1;
                if k == 5 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            },
        );
        assert_eq!(r, Err(SolveError::Stopped), "{method:?}");
        assert_eq!(seen, 6, "{method:?}: samples 0..=5 and no more");
    }
}

#[test]
fn method_none_is_a_setup_error() {
    let sys = chain6();
    let r = run_direct(
        &sys,
        &chain6_y0(),
        &settings(DirectMethod::None, 1e-8, 1e-10),
        &Sampling::default(),
        100,
    );
    assert!(matches!(r, Err(SolveError::Setup(_))), "{r:?}");
    let r = run_direct(
        &sys,
        &[0.0; 3],
        &settings(DirectMethod::Bdf, 1e-8, 1e-10),
        &Sampling::default(),
        100,
    );
    assert!(
        matches!(r, Err(SolveError::Setup(_))),
        "wrong y0 length: {r:?}"
    );
}

/// Max error of generalized-α against the exact solution with step h.
fn generalized_alpha_error(
    sys: &LinearSystem,
    y0: &[f64],
    rho: f64,
    h: f64,
    sampling: &Sampling,
) -> f64 {
    let (_, exact) = exact_samples(sys, y0, sampling);
    let s = DirectSettings {
        method: DirectMethod::GeneralizedAlpha,
        rho_inf: rho,
        step_s: Some(h),
        ..DirectSettings::default()
    };
    let (stats, got) = run_direct(sys, y0, &s, sampling, 10_000_000).unwrap();
    assert_eq!(stats.factorizations, 1);
    assert_eq!(
        stats.steps,
        ((sampling.count() - 1) as f64 * sampling.interval_s / h).round() as usize
    );
    rel_error(&got, &exact, sys.dofs())
}

#[test]
fn generalized_alpha_converges_at_second_order() {
    let sys = two_dof_nonproportional();
    let y0 = [0.02, -0.01, 0.0, 1.5];
    let sampling = Sampling {
        t_end_s: 5.0,
        interval_s: 0.05,
    };
    for rho in [0.9, 0.5] {
        let e1 = generalized_alpha_error(&sys, &y0, rho, 0.005, &sampling);
        let e2 = generalized_alpha_error(&sys, &y0, rho, 0.0025, &sampling);
        let e3 = generalized_alpha_error(&sys, &y0, rho, 0.00125, &sampling);
        let (r1, r2) = (e1 / e2, e2 / e3);
        println!(
            "generalized-α ρ∞ {rho}: errors {e1:.3e} {e2:.3e} {e3:.3e}, ratios {r1:.3} {r2:.3}"
        );
        // Second order: halving h divides the error by 4 (3.2 … 4.8 allows for the
        // pre-asymptotic part of the error).
        for r in [r1, r2] {
            assert!((3.2..=4.8).contains(&r), "ρ∞ {rho}: ratio {r}");
        }
    }
}

#[test]
fn generalized_alpha_with_rho_one_conserves_energy() {
    let sys = system(
        &[3.0, 0.4, 0.4, 1.0],
        &[0.0; 4],
        &[600.0, -200.0, -200.0, 250.0],
    );
    let y0 = [0.02, -0.01, 0.0, 1.5];
    let energy = |y: &[f64]| {
        let q = DVector::from_column_slice(&y[..2]);
        let v = DVector::from_column_slice(&y[2..]);
        0.5 * (v.dot(&(&sys.m * &v)) + q.dot(&(&sys.k * &q)))
    };
    let e0 = energy(&y0);
    let s = DirectSettings {
        method: DirectMethod::GeneralizedAlpha,
        rho_inf: 1.0,
        step_s: Some(0.01),
        ..DirectSettings::default()
    };
    let sampling = Sampling {
        t_end_s: 100.0,
        interval_s: 0.1,
    };
    let (_, got) = run_direct(&sys, &y0, &s, &sampling, 1_000_000).unwrap();
    let drift = got
        .iter()
        .map(|y| (energy(y) - e0).abs() / e0)
        .fold(0.0, f64::max);
    // The trapezoidal rule conserves the quadratic energy exactly: 10 000 steps of rounding.
    assert!(drift <= 1e-11, "energy drift {drift:e}");
    // ρ∞ = 0.5 dissipates: the same run loses energy, so the test above can fail.
    let s = DirectSettings {
        rho_inf: 0.5,
        step_s: Some(0.01),
        ..s
    };
    let (_, got) = run_direct(&sys, &y0, &s, &sampling, 1_000_000).unwrap();
    let last = energy(got.last().unwrap());
    assert!(last < e0 * (1.0 - 1e-4), "ρ∞ 0.5: {last} vs {e0}");
}

#[test]
fn negative_damping_is_unstable() {
    let sys = system(
        &[3.0, 0.4, 0.4, 1.0],
        &[-2.0, 0.3, 0.3, 0.5],
        &[600.0, -200.0, -200.0, 250.0],
    );
    let modes = analysis::complex_modes(&sys).unwrap();
    let unstable: Vec<_> = modes
        .modes
        .iter()
        .filter(|m| m.kind == ModeKind::Unstable)
        .collect();
    assert!(!unstable.is_empty(), "{:?}", modes.modes);
    assert!(unstable
        .iter()
        .all(|m| m.re > 0.0 && m.time_constant_s.is_none()));
    // An undamped system is marginal, not unstable: Re λ is rounding noise there.
    let undamped = system(
        &[3.0, 0.4, 0.4, 1.0],
        &[0.0; 4],
        &[600.0, -200.0, -200.0, 250.0],
    );
    let modes = analysis::complex_modes(&undamped).unwrap();
    assert!(
        modes.modes.iter().all(|m| m.kind == ModeKind::Underdamped),
        "{:?}",
        modes.modes
    );
    // And the exact solution of the unstable system still matches the exponential.
    let y0 = [0.01, 0.0, 0.0, 0.0];
    let sampling = Sampling {
        t_end_s: 5.0,
        interval_s: 0.05,
    };
    let (_, got) = exact_samples(&sys, &y0, &sampling);
    let a = reference_state_matrix(&sys);
    let reference: Vec<Vec<f64>> = (0..sampling.count())
        .map(|i| {
            reference_state(&a, &y0, sampling.time(i))
                .as_slice()
                .to_vec()
        })
        .collect();
    let err = rel_error(&got, &reference, 2);
    assert!(err <= 1e-10, "{err:e}");
}

#[test]
fn defective_system_falls_back_to_the_matrix_exponential() {
    // Two identical, uncoupled, critically damped oscillators:
    // a repeated, defective eigenvalue −ω of multiplicity 4.
    let omega: f64 = 4.0;
    let m = [2.0, 0.0, 0.0, 2.0];
    let f: Vec<f64> = m.iter().map(|v| 2.0 * omega * v).collect();
    let k: Vec<f64> = m.iter().map(|v| omega * omega * v).collect();
    let sys = system(&m, &f, &k);
    let modes = analysis::complex_modes(&sys).unwrap();
    println!("defective: condition number {:.2e}", modes.condition_number);
    assert!(modes.condition_number > MAX_CONDITION);
    assert!(modes.modes.iter().all(|m| m.kind == ModeKind::Overdamped));
    let y0 = [0.05, -0.02, 0.3, 0.1];
    let sampling = Sampling {
        t_end_s: 10.0,
        interval_s: 0.005,
    };
    let (method, got) = exact_samples(&sys, &y0, &sampling);
    assert_eq!(method, ExactMethod::MatrixExponential);
    let reference: Vec<Vec<f64>> = (0..sampling.count())
        .map(|i| {
            let t = sampling.time(i);
            (0..2)
                .map(|j| {
                    sdof_closed_form(2.0, 4.0 * omega, 2.0 * omega * omega, y0[j], y0[2 + j], t)
                })
                .collect()
        })
        .collect();
    let err = rel_error(&got, &reference, 2);
    println!("defective: error {err:.2e}");
    assert!(err <= 1e-10, "{err:e}");
}

/// A chain of n masses (2n states), tridiagonal M-free coupling: sparse for large n.
fn chain(n: usize) -> LinearSystem {
    let mut m = DMatrix::zeros(n, n);
    let mut k = DMatrix::zeros(n, n);
    let mut f = DMatrix::zeros(n, n);
    for i in 0..n {
        let s = 1.0 + 0.5 * (i as f64 * 0.7).sin();
        m[(i, i)] = 10.0 * s;
        k[(i, i)] = 2.0e4 * s;
        f[(i, i)] = 20.0 + 10.0 * (i % 3) as f64;
        if i + 1 < n {
            k[(i, i + 1)] = -0.9e4;
            k[(i + 1, i)] = -0.9e4;
            f[(i, i + 1)] = -5.0;
            f[(i + 1, i)] = -5.0;
            m[(i, i + 1)] = 0.5;
            m[(i + 1, i)] = 0.5;
        }
    }
    LinearSystem {
        sparse: None,
        coordinates: (0..n).map(|i| format!("q{i}")).collect(),
        m,
        f,
        k,
    }
}

#[test]
fn large_sparse_system_uses_the_sparse_backend_and_matches_exact() {
    // 300 states, 2 % fill: the sparse faer backend (FaerSparseMat + FaerSparseLU).
    let sys = chain(150);
    let mut y0 = vec![0.0; 300];
    y0[0] = 0.01;
    y0[150 + 75] = -1.0;
    let sampling = Sampling {
        t_end_s: 1.0,
        interval_s: 0.01,
    };
    let (method, exact) = exact_samples(&sys, &y0, &sampling);
    for m in [DirectMethod::Bdf, DirectMethod::Esdirk34] {
        let started = std::time::Instant::now();
        let (stats, got) =
            run_direct(&sys, &y0, &settings(m, 1e-8, 1e-10), &sampling, 100_000).unwrap();
        let err = rel_error(&got, &exact, sys.dofs());
        println!(
            "sparse 300 states {}: error {err:.2e} (exact by {method:?}), {} steps, {:.0} ms",
            stats.method,
            stats.steps,
            started.elapsed().as_secs_f64() * 1e3
        );
        assert_eq!(stats.linear_solver, "sparse-faer-lu");
        // Same promise as the 12-state case at rtol 1e-8.
        assert!(err <= 1e-5, "{err:e}");
    }
}

#[test]
fn bdf_starts_on_heavy_stiff_undamped_systems() {
    // diffsol starts a mass-matrix problem from f(y0) as if it were ẏ (off by M); for
    // m = 100 kg, k = 3.8e6 N/m that once made BDF's first step shrink to nothing at t = 0.
    // The start now uses M⁻¹ f(y0): the same ω = 194 rad/s at every mass from 1 kg to 1e5 kg
    // follows the closed form to the default tolerance's promise.
    let sampling = Sampling {
        t_end_s: 1.0,
        interval_s: 0.005,
    };
    let omega: f64 = 194.0;
    let mut steps = Vec::new();
    for m in [1.0, 100.0, 1e3, 1e5] {
        let k = m * omega * omega;
        let sys = sdof(m, 0.0, k);
        let y0 = [1.0, 0.0];
        let (stats, got) = run_direct(
            &sys,
            &y0,
            &settings(DirectMethod::Bdf, 1e-8, 1e-10),
            &sampling,
            1_000_000,
        )
        .unwrap_or_else(|e| panic!("m = {m} kg: {e}"));
        let reference: Vec<Vec<f64>> = (0..sampling.count())
            .map(|i| vec![sdof_closed_form(m, 0.0, k, 1.0, 0.0, sampling.time(i))])
            .collect();
        let err = rel_error(&got, &reference, 1);
        println!("m = {m} kg: error {err:.2e}, {} steps", stats.steps);
        assert!(err <= 1e-5, "m = {m} kg: {err:e}");
        steps.push(stats.steps as f64);
    }
    // The mass no longer matters to the integration: the same number of steps within 20 %.
    let (lo, hi) = steps
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), s| (l.min(*s), h.max(*s)));
    assert!(hi <= 1.2 * lo, "steps {steps:?}");
}
