//! Criterion benches of the learning laws on the seed plant (planar double integrator, ZOH,
//! nominal m = 1, actual m = 0.8, x_0 = 0) with a **fixed dt = 0.05** (T = N·dt grows with N;
//! N = 200 is the seed's trial), the seed's circle as reference.
//!
//! - `setup/lu/N`: the LU factorization of the dense G_nominal (what `InverseSolver::Lu`
//!   builds once; the lifting itself is `lift/dense/N` in the `model` bench).
//! - `plant/trial/N`: one simulated trial of the actual plant, y = G u by forward simulation —
//!   the unit the matrix-free laws are measured against.
//! - `iteration/<law>/N`: one iteration of a law = one trial of the actual plant, the error
//!   e = y_ref − y, and the law's update (including the trials the update itself runs: the
//!   model-free gradient measures Gᵀe with one extra trial). Laws: `qp_lu` (ILC-QP, LU of G
//!   reused), `qp_recursion` (ILC-QP by the O(N·n²) plant-inversion recursion), `lqr`
//!   (Δu = −K e, K dense), `mf` (model-free gradient, BB step), `pd` (D² learning function,
//!   γ = 1, no Q-filter), `norm_optimal` (q = 1, r = 1e-4: the two-pass Riccati form, also
//!   at N = 10⁴ and 10⁵) and `norm_optimal_dense` (the same law by the Cholesky factor of
//!   qGᵀG + rI, the path it replaced). `mf` and `pd` also run at N = 10⁴ and 10⁵.
//!
//! Every factorization and gain is built outside the timed loop.
//!
//! `cargo bench -p ilc-bench --bench laws`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use ilc_bench::{seed_actual, seed_nominal, seed_reference, sequential_faer};
use ilc_laws::norm_optimal::NormOptimalParams;
use ilc_laws::{
    Design, FilterParams, GradientParams, InverseParams, InverseSolver, LawError, LearningLaw,
    LqrMethod, LqrParams, Nominal, Plant, SimulatedPlant, TrialView,
};
use std::hint::black_box;
use std::time::Duration;

const DENSE_N: [usize; 5] = [100, 200, 500, 1000, 2000];
const MATRIX_FREE_N: [usize; 7] = [100, 200, 500, 1000, 2000, 10_000, 100_000];

/// Everything one iteration needs, built outside the timed loop.
struct Setup {
    nominal: Nominal,
    plant: SimulatedPlant,
    reference: Vec<f64>,
    u: Vec<f64>,
    y: Vec<f64>,
    e: Vec<f64>,
    next: Vec<f64>,
}

impl Setup {
    fn new(n: usize) -> Self {
        let nominal = seed_nominal(n);
        let plant = seed_actual(n);
        let reference = seed_reference(nominal.window()).lifted().to_vec();
        // A smooth input of the right size (u_0 = 0 would make some products trivial).
        let u: Vec<f64> = (0..nominal.n_inputs())
            .map(|i| 0.1 * (i as f64 * 0.01).sin())
            .collect();
        let len = nominal.n_outputs();
        Self {
            nominal,
            plant,
            reference,
            next: vec![0.0; u.len()],
            u,
            y: vec![0.0; len],
            e: vec![0.0; len],
        }
    }

    /// One ILC iteration: trial, error, update (u is kept, so every call does the same work).
    fn iteration(&mut self, law: &mut dyn LearningLaw, k: usize) {
        self.plant.run(&self.u, &mut self.y).expect("trial");
        let mut norm = 0.0;
        for ((e, r), y) in self.e.iter_mut().zip(&self.reference).zip(&self.y) {
            *e = r - y;
            norm += *e * *e;
        }
        let view = TrialView {
            iteration: k,
            u: &self.u,
            y: &self.y,
            e: &self.e,
            error_norm: norm.sqrt(),
        };
        law.update(&view, &mut self.plant, &mut self.next)
            .expect("update");
        black_box(&self.next);
    }
}

fn setup_lu(c: &mut Criterion) {
    let mut group = c.benchmark_group("setup/lu");
    group.sample_size(10);
    for n in DENSE_N {
        let nominal = seed_nominal(n);
        let g = nominal.dense().expect("lifting").matrix();
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| black_box(g).partial_piv_lu())
        });
    }
    group.finish();
}

fn plant_trial(c: &mut Criterion) {
    let mut group = c.benchmark_group("plant/trial");
    for n in MATRIX_FREE_N {
        let mut s = Setup::new(n);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| s.plant.run(black_box(&s.u), &mut s.y).expect("trial"))
        });
    }
    group.finish();
}

fn bench_law(c: &mut Criterion, name: &str, sizes: &[usize], design: &dyn Fn() -> Box<dyn Design>) {
    let mut group = c.benchmark_group(format!("iteration/{name}"));
    for &n in sizes {
        if n >= 1000 {
            group.sample_size(20);
        }
        let mut s = Setup::new(n);
        let mut law = design().design(&s.nominal).expect("design");
        // Warm the law's state (BB needs a previous gradient).
        s.iteration(law.as_mut(), 0);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| s.iteration(law.as_mut(), 1))
        });
    }
    group.finish();
}

/// Norm-optimal ILC by its dense path (the check of the two-pass form).
struct DenseNormOptimal(NormOptimalParams);

impl Design for DenseNormOptimal {
    fn design(&self, nominal: &Nominal) -> Result<Box<dyn LearningLaw>, LawError> {
        self.0.design_dense(nominal)
    }
}

fn iterations(c: &mut Criterion) {
    let norm_optimal = NormOptimalParams {
        q: 1.0,
        r: 1e-4,
        effort: 0.0,
    };
    bench_law(c, "norm_optimal", &MATRIX_FREE_N, &|| {
        Box::new(norm_optimal)
    });
    bench_law(c, "norm_optimal_dense", &DENSE_N, &|| {
        Box::new(DenseNormOptimal(norm_optimal))
    });
    bench_law(c, "qp_lu", &DENSE_N, &|| {
        Box::new(InverseParams {
            solver: InverseSolver::Lu,
            gain: 1.0,
        })
    });
    bench_law(c, "qp_recursion", &MATRIX_FREE_N, &|| {
        Box::new(InverseParams {
            solver: InverseSolver::Recursion,
            gain: 1.0,
        })
    });
    bench_law(c, "lqr", &DENSE_N, &|| {
        Box::new(LqrParams {
            q: 10.0,
            r: 0.1,
            method: LqrMethod::Structured,
        })
    });
    bench_law(c, "mf", &MATRIX_FREE_N, &|| {
        Box::new(GradientParams::default())
    });
    bench_law(c, "pd", &MATRIX_FREE_N, &|| {
        Box::new(FilterParams::default())
    });
}

fn sequential() -> Criterion {
    sequential_faer();
    Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
}

criterion_group! {
    name = benches;
    config = sequential();
    targets = setup_lu, plant_trial, iterations
}
criterion_main!(benches);
