//! `initial_input = { kind = "constant", value = [...] }`: u_0 holds the value per channel at
//! every sample, and the scenario's initial errors are those of that input on both models
//! (checked against a direct simulation).
use ilc_run::batch::build_scenario;
use ilc_run::schema::load_str;
use std::path::Path;

#[test]
fn a_constant_initial_input_is_the_value_at_every_sample() {
    let text = r#"name = "constant"
[time]
dt = 0.05
steps = 40
[plant.nominal]
kind = "double_integrator"
[plant.actual]
kind = "double_integrator"
velocity_gain = 0.8
[reference]
kind = "circle"
center = [-1.0, 0.0]
radius = 1.0
[initial_input]
kind = "constant"
value = [0.1, -0.2]
[[run]]
name = "qp"
kind = "qp"
"#;
    let loaded = load_str(Path::new("c.toml"), text.into()).expect("config");
    let s = build_scenario(&loaded).expect("scenario");
    assert_eq!(s.initial.kind, "constant");
    assert_eq!(s.initial.u0.len(), 80);
    assert!(s.initial.u0.chunks(2).all(|c| c == [0.1, -0.2]));
    assert!((s.initial.max_abs_input - 0.2).abs() < 1e-15);
    let sim = s
        .actual_model
        .simulate(&[0.0; 4], &s.initial.u0)
        .expect("simulate");
    let r = s.reference.lifted();
    let e: f64 = sim.outputs()[2..]
        .iter()
        .zip(r)
        .map(|(y, r)| (r - y) * (r - y))
        .sum::<f64>()
        .sqrt();
    assert!(
        (e - s.initial.error_actual).abs() < 1e-12,
        "{e} vs {}",
        s.initial.error_actual
    );
}
