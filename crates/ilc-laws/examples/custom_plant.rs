//! A user-defined plant: a mass-spring-damper "machine" simulated by hand, standing for
//! hardware that only the `Plant` trait knows about. ILC-QP is designed on a (deliberately
//! wrong) nominal model; the model-free gradient law uses no model at all.
//!
//! ```text
//! cargo run -p ilc-laws --example custom_plant
//! ```
use ilc_laws::prelude::*;
use ilc_laws::Plant;

/// m ẍ + c ẋ + k x = u, driven through a zero-order hold and measured (position) at every
/// sample; integrated with classical Runge–Kutta, 20 substeps per sample. On real hardware
/// `run` would stream u to the drive and read the encoder instead.
struct MassSpringDamper {
    mass: f64,
    damping: f64,
    stiffness: f64,
    dt: f64,
    n_steps: usize,
    trials: usize,
}

impl MassSpringDamper {
    fn accel(&self, x: f64, v: f64, u: f64) -> f64 {
        (u - self.damping * v - self.stiffness * x) / self.mass
    }
}

impl Plant for MassSpringDamper {
    fn n_inputs(&self) -> usize {
        self.n_steps
    }
    fn n_outputs(&self) -> usize {
        self.n_steps
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        if u.len() != self.n_steps || y.len() != self.n_steps {
            return Err(ModelError::Dimension {
                what: "mass-spring-damper input/output",
                rows: u.len().min(y.len()),
                cols: 1,
                expected: format!("length {}", self.n_steps),
            }
            .into());
        }
        // Every trial starts at rest at the origin (the machine is homed between trials).
        let (mut x, mut v) = (0.0, 0.0);
        let h = self.dt / 20.0;
        // Relative degree 1: u_t first shows in the sample y_{t+1}, which is block t.
        for (&ut, yt) in u.iter().zip(y.iter_mut()) {
            for _ in 0..20 {
                let (k1x, k1v) = (v, self.accel(x, v, ut));
                let (k2x, k2v) = (
                    v + 0.5 * h * k1v,
                    self.accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v, ut),
                );
                let (k3x, k3v) = (
                    v + 0.5 * h * k2v,
                    self.accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v, ut),
                );
                let (k4x, k4v) = (v + h * k3v, self.accel(x + h * k3x, v + h * k3v, ut));
                x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
                v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
            *yt = x;
        }
        self.trials += 1;
        Ok(())
    }
    fn trials(&self) -> usize {
        self.trials
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (dt, n_steps) = (0.01, 200);
    let machine = || MassSpringDamper {
        mass: 1.0,
        damping: 0.8,
        stiffness: 20.0,
        dt,
        n_steps,
        trials: 0,
    };
    // The nominal model is 10 % off in mass and stiffness.
    let (m, c, k) = (1.1, 0.8, 18.0);
    let continuous = StateSpace::new(
        faer::mat![[0.0, 1.0], [-k / m, -c / m]],
        faer::mat![[0.0], [1.0 / m]],
        faer::mat![[1.0, 0.0]],
        None,
        TimeDomain::Continuous,
    )?;
    let nominal = Nominal::new(
        continuous.discretize(dt, Discretization::ZeroOrderHold)?,
        n_steps,
        vec![0.0; 2],
    )?;
    // A smooth rest-to-rest move of 5 cm and back, on the nominal output window.
    let period = n_steps as f64 * dt;
    let reference = Reference::from_fn(nominal.window(), 1, |step| {
        let t = step as f64 * dt;
        [0.025 * (1.0 - (2.0 * std::f64::consts::PI * t / period).cos())]
    })?;
    let u0 = vec![0.0; n_steps];
    let rules = StopRules {
        tolerance: 1e-4,
        max_iterations: 60,
        ..StopRules::default()
    };

    let mut plant = machine();
    let mut qp = InverseParams::default().design(&nominal)?;
    let o = TrialLoop::new(rules).run(&mut qp, &mut plant, reference.lifted(), &u0)?;
    println!(
        "ILC-QP:   {} after {} iterations ({} trials): ‖e‖₂ {:.3e} → {:.3e}",
        o.status,
        o.iterations,
        o.trials,
        o.history.error_2[0],
        o.final_error()
    );
    assert_eq!(o.status, Status::Converged);

    // The gradient law needs no model: only the trial's dimensions (N, m = p = 1).
    let mut plant = machine();
    let mut gradient = GradientParams {
        step: StepRule::Safeguarded { fallback: 1.0 },
    }
    .design_model_free(n_steps, 1, 1)?;
    let o = TrialLoop::new(rules).run(&mut gradient, &mut plant, reference.lifted(), &u0)?;
    println!(
        "gradient: {} after {} iterations ({} trials): ‖e‖₂ {:.3e} → {:.3e}",
        o.status,
        o.iterations,
        o.trials,
        o.history.error_2[0],
        o.final_error()
    );
    // Safeguarded steps never raise the error of a linear plant.
    assert!(o
        .history
        .error_2
        .windows(2)
        .all(|w| w[1] <= w[0] * (1.0 + 1e-9)));
    assert!(o.final_error() < 0.1 * o.history.error_2[0]);
    Ok(())
}
