//! The matrix-free contraction certificate (Lanczos on G, G⁻¹ and I − G_a G_n⁻¹, the spectral
//! radius from the first Markov parameters) against the dense SVDs and eigenvalues, on plants
//! whose mismatch is not proportional (so no shortcut applies) and N·p above the dense default.
use ilc_run::batch::build_scenario;
use ilc_run::schema::load_str;
use proptest::prelude::*;
use std::path::Path;

fn config(nominal: &str, actual: &str, steps: usize) -> String {
    format!(
        r#"name = "cert"
[time]
dt = 0.05
steps = {steps}
[plant.nominal]
{nominal}
[plant.actual]
{actual}
[reference]
kind = "circle"
center = [-1.0, 0.0]
radius = 1.0
[[run]]
name = "qp"
kind = "qp"
"#
    )
}

/// (Lanczos, dense) certificates of a config.
fn both(text: String) -> (ilc_model::Contraction, ilc_model::Contraction, usize) {
    let loaded = load_str(Path::new("cert.toml"), text).expect("config");
    of_scenario(&loaded)
}

fn of_scenario(
    loaded: &ilc_run::schema::Loaded,
) -> (ilc_model::Contraction, ilc_model::Contraction, usize) {
    let scenario = build_scenario(loaded).expect("scenario");
    let (fast, how) = scenario.lanczos_contraction().expect("lanczos");
    assert_eq!(how.method, "lanczos");
    assert!(how.converged, "{how:?}");
    let (dense, _) = scenario.dense_contraction().expect("dense");
    (fast, dense, how.iterations)
}

/// The configs as shipped (N = 200, where the default is dense): the seed (proportional, the
/// dense side takes its exact shortcut) and the general plant.
#[test]
fn lanczos_equals_the_dense_certificate_on_the_seed_and_the_general_plant_configs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    for name in ["seed", "general-plant"] {
        let loaded =
            ilc_run::schema::load(&root.join(format!("configs/{name}.toml"))).expect("config");
        let (fast, dense, _) = of_scenario(&loaded);
        agree(&fast, &dense, 1e-6);
        close(
            fast.spectral_radius,
            dense.spectral_radius,
            1e-9,
            "spectral radius",
        );
    }
}

fn close(a: f64, b: f64, rel: f64, what: &str) {
    assert!(
        (a - b).abs() <= rel * b.abs().max(1e-300),
        "{what}: Lanczos {a} vs dense {b}"
    );
}

/// The four numbers agree: σ_max to 1e-9, the others to `rel` (σ_min, the norm and the radius
/// come through G⁻¹ and carry its condition number's round-off).
fn agree(fast: &ilc_model::Contraction, dense: &ilc_model::Contraction, rel: f64) {
    close(fast.sigma_max, dense.sigma_max, 1e-9, "σ_max");
    close(fast.sigma_min, dense.sigma_min, rel, "σ_min");
    close(fast.norm, dense.norm, rel, "‖I − G_a G_n⁻¹‖₂");
    close(
        fast.spectral_radius,
        dense.spectral_radius,
        rel,
        "spectral radius",
    );
}

/// The general-plant pair (a damped model, a discrete actual plant) at N = 300 (N·p = 600).
#[test]
fn lanczos_equals_the_dense_certificate_on_the_general_plant() {
    let nominal = r#"kind = "state_space"
time = "continuous"
a = [[0.0, 1.0, 0.0, 0.0], [0.0, -0.2, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -0.2]]
b = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]
c = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]"#;
    let actual = r#"kind = "state_space"
time = "discrete"
a = [[1.0, 0.05, 0.0, 0.0], [0.0, 0.985, 0.0, 0.0], [0.0, 0.0, 1.0, 0.05], [0.0, 0.0, 0.0, 0.985]]
b = [[0.0011364, 0.0], [0.04545, 0.0], [0.0, 0.0011364], [0.0, 0.04545]]
c = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]"#;
    let (fast, dense, iterations) = both(config(nominal, actual, 300));
    agree(&fast, &dense, 1e-6);
    assert!(iterations < 200, "{iterations} Lanczos steps");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    /// Random stable, minimum-phase second-order plants per axis (poles and gain drawn),
    /// nominal and actual drawn independently: the two certificates agree.
    #[test]
    fn lanczos_equals_dense_on_random_stable_plants(
        wn in 0.5f64..3.0, zeta in 0.3f64..1.2, k in 0.5f64..2.0,
        wn_a in 0.5f64..3.0, zeta_a in 0.3f64..1.2, k_a in 0.5f64..2.0,
    ) {
        let plant = |wn: f64, zeta: f64, k: f64| format!(
            "kind = \"state_space\"\ntime = \"continuous\"\na = [[0.0, 1.0, 0.0, 0.0], [{a10}, {a11}, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, {a10}, {a11}]]\nb = [[0.0, 0.0], [{k}, 0.0], [0.0, 0.0], [0.0, {k}]]\nc = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]",
            a10 = -wn * wn, a11 = -2.0 * zeta * wn,
        );
        let (fast, dense, _) = both(config(&plant(wn, zeta, k), &plant(wn_a, zeta_a, k_a), 250));
        agree(&fast, &dense, 1e-7);
    }
}
