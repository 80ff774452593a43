//! Partial modes (shift-invert Lanczos) against the dense eigen-decomposition, on every size
//! where both run: well separated, repeated and near-repeated eigenvalues, a singular K
//! (rigid-body modes) and an indefinite K.

use excavator_dyn::analysis::{self, ComplexModes, NormalModes};
use excavator_dyn::system::LinearSystem;
use nalgebra::DMatrix;

/// A fixed-free chain of n masses with springs and dampers of varying size; `ground` adds a
/// spring to ground at the first mass (false: free-free, one rigid-body mode).
fn chain(n: usize, ground: bool, seed: f64) -> LinearSystem {
    let mut m = DMatrix::zeros(n, n);
    let mut k = DMatrix::zeros(n, n);
    let mut f = DMatrix::zeros(n, n);
    for i in 0..n {
        let s = 1.0 + 0.5 * ((i as f64 + seed) * 0.7).sin();
        m[(i, i)] = 50.0 * s;
        f[(i, i)] += 2.0 + (i % 3) as f64;
        if i + 1 < n {
            let ks = 2.0e5 * (1.0 + 0.3 * ((i as f64 + seed) * 1.3).cos());
            k[(i, i)] += ks;
            k[(i + 1, i + 1)] += ks;
            k[(i, i + 1)] -= ks;
            k[(i + 1, i)] -= ks;
            if i % 3 == 0 {
                f[(i, i)] += 40.0;
                f[(i + 1, i + 1)] += 40.0;
                f[(i, i + 1)] -= 40.0;
                f[(i + 1, i)] -= 40.0;
            }
        }
    }
    if ground {
        k[(0, 0)] += 3.0e5;
    }
    LinearSystem {
        sparse: None,
        coordinates: (0..n).map(|i| format!("x{i}")).collect(),
        m,
        f,
        k,
    }
}

/// Two copies of `a` side by side with no coupling, the second scaled by `1 + eps` in K:
/// every eigenvalue doubled (eps = 0) or split by eps relative.
fn twin(a: &LinearSystem, eps: f64) -> LinearSystem {
    let n = a.dofs();
    let block = |x: &DMatrix<f64>, s: f64| {
        let mut out = DMatrix::zeros(2 * n, 2 * n);
        out.view_mut((0, 0), (n, n)).copy_from(x);
        out.view_mut((n, n), (n, n)).copy_from(&(x * s));
        out
    };
    LinearSystem {
        sparse: None,
        coordinates: (0..2 * n).map(|i| format!("y{i}")).collect(),
        m: block(&a.m, 1.0),
        f: block(&a.f, 1.0),
        k: block(&a.k, 1.0 + eps),
    }
}

fn partial(sys: &LinearSystem, count: usize) -> NormalModes {
    analysis::lowest_normal_modes(&sys.to_sparse(), count, &|_| true).expect("Lanczos converges")
}

/// Frequencies within `tol` relative (absolute against the largest when ω² ≈ 0), and the
/// shapes of every group of (near-)equal eigenvalues spanning the same subspace: for a
/// simple eigenvalue that is the shape up to sign.
fn assert_match(sys: &LinearSystem, count: usize, tol: f64) {
    let dense = analysis::normal_modes(sys).expect("dense");
    let part = partial(sys, count);
    assert_eq!(part.modes.len(), count);
    let top = dense.modes.last().unwrap().omega_squared.abs();
    for j in 0..count {
        let (a, b) = (part.modes[j].omega_squared, dense.modes[j].omega_squared);
        if b.abs() <= 1e-12 * top {
            // Zero to the dense solver's rounding (a rigid-body mode): zero here too.
            assert!(
                a.abs() <= 1e-12 * top,
                "mode {j}: ω² {a:e}, dense {b:e} ≈ 0"
            );
        } else {
            let err = (a - b).abs() / b.abs();
            assert!(
                err <= tol,
                "mode {j}: ω² {a:e} vs dense {b:e} (rel {err:e})"
            );
        }
        let res = part.modes[j]
            .residual
            .expect("partial modes carry residuals");
        assert!(res < 1e-9, "mode {j}: residual {res:e}");
    }
    // Group the dense eigenvalues into clusters (relative gap < 1e-6) and compare the
    // subspaces through the M-orthogonal projector: ‖Φ_pᵀ M Φ_d‖ has singular values 1.
    let mphi = &sys.m * &part.shapes;
    let mut start = 0;
    while start < count {
        let mut end = start + 1;
        let w = |j: usize| dense.modes[j].omega_squared;
        while end < dense.modes.len()
            && (w(end) - w(end - 1)).abs() <= 1e-6 * w(end).abs().max(1e-9 * top)
        {
            end += 1;
        }
        if end > count {
            break; // the cluster is cut by the count: its subspace is not determined
        }
        let pd = dense.shapes.columns(start, end - start);
        let pp = mphi.columns(start, end - start);
        let overlap = pp.transpose() * pd;
        let sv = overlap.singular_values();
        for s in sv.iter() {
            assert!(
                (s - 1.0).abs() < 1e-7,
                "modes {start}..{end}: subspaces differ (singular value {s})"
            );
        }
        if end - start == 1 {
            // A simple mode: the same shape, with the same sign convention.
            let d = (part.shapes.column(start) - dense.shapes.column(start)).amax();
            let scale = dense.shapes.column(start).amax();
            assert!(d <= 1e-6 * scale, "mode {start}: shape differs by {d:e}");
        }
        start = end;
    }
}

#[test]
fn well_separated_chain_matches_dense() {
    for (n, count) in [(12, 5), (60, 20), (300, 50), (600, 50)] {
        assert_match(&chain(n, true, 0.0), count, 1e-9);
    }
}

#[test]
fn repeated_eigenvalues_are_all_found() {
    // Every eigenvalue of the twin has multiplicity 2.
    let sys = twin(&chain(80, true, 0.3), 0.0);
    assert_match(&sys, 20, 1e-9);
    // Multiplicity 3: three identical uncoupled oscillators among others.
    let n = 40;
    let mut m = DMatrix::identity(n, n);
    let mut k = DMatrix::zeros(n, n);
    for i in 0..n {
        k[(i, i)] = if i < 3 {
            100.0
        } else {
            200.0 + 10.0 * i as f64
        };
        m[(i, i)] = 1.0 + (i % 2) as f64 * 0.0;
    }
    let sys = LinearSystem {
        sparse: None,
        coordinates: (0..n).map(|i| format!("z{i}")).collect(),
        f: DMatrix::identity(n, n) * 0.1,
        m,
        k,
    };
    assert_match(&sys, 6, 1e-9);
}

#[test]
fn near_repeated_eigenvalues_are_resolved() {
    for eps in [1e-4, 1e-7] {
        let sys = twin(&chain(70, true, 0.1), eps);
        let dense = analysis::normal_modes(&sys).unwrap();
        let part = partial(&sys, 16);
        for j in 0..16 {
            let (a, b) = (part.modes[j].omega_squared, dense.modes[j].omega_squared);
            assert!(
                (a - b).abs() <= 1e-9 * b,
                "eps {eps}, mode {j}: {a:e} vs {b:e}"
            );
        }
        // Each pair is split by eps: both members are there.
        for p in 0..8 {
            let (a, b) = (
                part.modes[2 * p].omega_squared,
                part.modes[2 * p + 1].omega_squared,
            );
            let split = (b - a) / a;
            assert!(
                (split - eps).abs() < 1e-3 * eps + 1e-10,
                "pair {p}: split {split:e}"
            );
        }
    }
}

#[test]
fn singular_and_indefinite_stiffness() {
    // Free-free: one rigid-body mode at ω² = 0.
    let sys = chain(100, false, 0.5);
    let part = partial(&sys, 10);
    assert_eq!(part.modes[0].omega_rad_s, 0.0, "{:?}", part.modes[0]);
    // The first shift lies ~10⁸ times closer to ω² = 0 than to the 10th mode, which leaves
    // residuals of ~10⁻⁹; the search is repeated with a shift closer to the spectrum.
    let info = part.partial.as_ref().unwrap();
    assert!(info.shift < -1e-3, "second shift {:e}", info.shift);
    assert!(
        info.max_normal_residual < 1e-11,
        "residual {:e}",
        info.max_normal_residual
    );
    assert_match(&sys, 10, 1e-9);
    // A negative spring at the first mass: one negative ω², found first.
    let mut sys = chain(100, true, 0.5);
    sys.k[(0, 0)] -= 6.0e5;
    let dense = analysis::normal_modes(&sys).unwrap();
    assert!(dense.modes[0].omega_squared < 0.0);
    let part = partial(&sys, 8);
    assert!(part.k_indefinite);
    assert_match(&sys, 8, 1e-9);
}

/// The lowest `k` normal modes of `sys` by Lanczos, and its complex modes projected onto
/// them.
fn projected(sys: &LinearSystem, k: usize) -> (NormalModes, ComplexModes) {
    let sparse = sys.to_sparse();
    let mut normal = analysis::lowest_normal_modes(&sparse, k, &|_| true).unwrap();
    let reduced = analysis::projected_system(&normal);
    let complex = analysis::projected_complex_modes(&sparse, &mut normal, &reduced).unwrap();
    (normal, complex)
}

#[test]
fn projected_complex_modes_of_proportional_damping_are_exact() {
    // F = αM + βK: the projection onto the normal modes is exact, residuals at rounding.
    let mut sys = chain(200, true, 0.2);
    sys.f = &sys.m * 0.5 + &sys.k * 1e-4;
    let (normal, complex) = projected(&sys, 12);
    let dense = analysis::complex_modes(&sys).unwrap();
    for (j, m) in complex.modes.iter().enumerate() {
        let r = m.residual.unwrap();
        assert!(r < 1e-10, "pair {j}: residual {r:e}");
        let d = &dense.modes[j];
        assert!(
            (m.re - d.re).abs() <= 1e-9 * d.frequency_hz * 6.3,
            "{m:?} vs {d:?}"
        );
        assert!(
            (m.im - d.im).abs() <= 1e-9 * d.frequency_hz * 6.3,
            "{m:?} vs {d:?}"
        );
    }
    let info = normal.partial.as_ref().unwrap();
    assert!(info.max_complex_residual < 1e-10);
    // Non-proportional damping: the residuals say how far the projection is.
    let sys = chain(200, true, 0.2);
    let (_, complex) = projected(&sys, 12);
    assert!(complex.modes.iter().all(|m| m.residual.unwrap() > 0.0));
    // Projected onto every normal mode, the projection is exact whatever the damping: each
    // pair's shape (real and imaginary parts) solves the full quadratic eigenproblem to
    // rounding and is as complex as the dense path's.
    let sys = chain(40, true, 0.2);
    let (_, complex) = projected(&sys, 40);
    let dense = analysis::complex_modes(&sys).unwrap();
    for (j, m) in complex.modes.iter().enumerate() {
        let r = m.residual.unwrap();
        assert!(r < 1e-10, "pair {j}: residual {r:e}");
        let d = &dense.modes[j];
        assert!(
            (m.complexity - d.complexity).abs() <= 1e-6,
            "pair {j}: complexity {} vs dense {}",
            m.complexity,
            d.complexity
        );
    }
}

#[test]
fn the_progress_hook_stops_the_search() {
    let sys = chain(400, true, 0.0);
    let calls = std::cell::Cell::new(0usize);
    let r = analysis::lowest_normal_modes(&sys.to_sparse(), 30, &|f| {
        assert!((0.0..=1.0).contains(&f), "fraction {f}");
        calls.set(calls.get() + 1);
        calls.get() < 5
    });
    assert_eq!(r.unwrap_err(), analysis::AnalysisError::Stopped);
    assert_eq!(calls.get(), 5);
}
