use excavator_dyn::assembly::excavator::assemble;
use excavator_dyn::assembly::kinematics::*;
use excavator_dyn::examples;
use excavator_dyn::model::Model;

#[test]
fn explore() {
    let req = examples::default_request(80.0);
    let Model::Excavator(m) = &req.model else {
        panic!()
    };
    let (sys, asm) = assemble(m, "/model").unwrap();
    println!("M = {:.4}", sys.m);
    println!("K = {:.4e}", sys.k);
    println!("F = {:.4e}", sys.f);
    for d in &asm.derived {
        println!("{} = {:.6e} {} ({})", d.name, d.value, d.unit, d.source);
    }
    println!("{:#?}", asm.statics);
    println!("{:#?}", asm.chambers);
    println!("{:#?}", asm.notes);
    println!("{:#?}", working_range(m, 1.0));
    for (r, h) in [
        (4.5, 0.0),
        (6.0, 0.0),
        (7.5, 0.0),
        (4.5, 3.0),
        (6.0, 3.0),
        (6.0, 4.5),
    ] {
        println!(
            "{:?}",
            lift_chart_point(m, r, h, &LiftChartSettings::default())
        );
    }
    // modes
    let l = sys.m.clone().cholesky().unwrap();
    let li = l.l().try_inverse().unwrap();
    let a = &li * &sys.k * li.transpose();
    let e = a.symmetric_eigen();
    println!(
        "omega^2 {:?}",
        e.eigenvalues
            .iter()
            .map(|w| w.max(0.0).sqrt() / (2.0 * std::f64::consts::PI))
            .collect::<Vec<_>>()
    );
}
