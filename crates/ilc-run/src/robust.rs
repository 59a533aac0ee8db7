//! What `ilc check` certifies per run: the 2-norm of the run's *own* iteration operator as
//! an interval `[lower, upper]` whose upper end is proved ([`ilc_model::bound`]), and, with
//! an `[uncertainty]` set, a robust verdict over the set's plants with a witness plant when
//! the error can grow, and (`--suggest`) the fastest parameter that keeps the verdict.
//!
//! The operator is found by probing the designed law ([`ilc_laws::operator::LinearUpdate`]):
//! e_{k+1} = (I − G B) e_k for a law without a Q-filter (the error never grows when
//! ‖·‖₂ ≤ 1), u_{k+1} − u_∞ = (A − B G)(u_k − u_∞) otherwise (the *input* converges when
//! ‖·‖₂ < 1, to a fixed point whose error the operator does not bound). The constrained law
//! gives its linear part (bounds inactive) itself. Laws that remember, measure with a memory
//! (Barzilai–Borwein) or solve a QP per update have no fixed operator: they say so.
//!
//! Verdicts over a box of parameters are decided on a grid that contains the box's corners:
//! each grid plant's bound is proved; between the grid points the verdict is not (the set
//! is a continuum), and the output says so (`basis`). A weight W adds the rigorous term
//! ‖T_W‖·‖G B‖ for every Δ with ‖Δ‖∞ ≤ 1 (T_N of a causal product is the product of the
//! T_N's).
use crate::methods::{Method, RunSpec, Runs};
use crate::scenario::{Scenario, PROBE_MAX as EXACT_MAX};
use crate::uncertainty::UncertaintySpec;
use anyhow::{anyhow, Result};
use faer::{Mat, MatRef};
use ilc_laws::operator::{Domain, LinearUpdate};
use ilc_model::bound::{dense_norm, norm_at_most, toeplitz_bound, BoundKind, Certificate};
use ilc_model::{DenseLifted, LiftedOperator, Plant, SimulatedPlant, StateSpace};
use serde::Serialize;

/// A plant of the set that makes the error (or the input's distance) grow.
#[derive(Debug, Clone, Serialize)]
pub struct Witness {
    /// The plant, e.g. `actuator_lag = 0.03, mass = 1, damping = 0`.
    pub plant: String,
    /// Its range values (in `[uncertainty.ranges]` order; empty for a listed plant).
    pub values: Vec<f64>,
    /// Δ = ±1 when the growing plant is (1 ± W)·P (None: the plant itself).
    pub delta: Option<f64>,
    /// ‖M v‖/‖v‖ > 1 for its worst direction v (the top right singular vector): the growth
    /// in one trial from there, a proved lower end.
    pub growth: f64,
    /// The simulated ‖M^k v‖ for k = 0..=20 from that direction (‖v‖ = 1).
    pub from_worst: Vec<f64>,
    /// The simulated ‖e_k‖ (error domain) from this config's u_0 on that plant, k = 0..=50.
    pub from_u0: Vec<f64>,
}

/// A run's robust verdict over the `[uncertainty]` set.
#[derive(Debug, Clone, Serialize)]
pub struct Robust {
    /// true: a proved bound ≤ 1 on every plant of the grid; false: a plant of the set on which
    /// it grows (the witness); None: unknown.
    pub robust: Option<bool>,
    /// Why, in words, with the numbers.
    pub reason: String,
    /// What the verdict rests on, e.g. `27 grid plants (corners included), each a proved
    /// bound; between them not proved`.
    pub basis: String,
    /// The largest proved upper bound over the set's plants (with the weight's term).
    pub worst_upper: f64,
    /// The plant where it is reached.
    pub worst_plant: String,
    /// The plant that makes it grow, when there is one.
    pub witness: Option<Witness>,
}

/// A suggested parameter: the fastest value found whose verdict is robust.
#[derive(Debug, Clone, Serialize)]
pub struct Suggestion {
    /// The run's key, e.g. `r`.
    pub key: String,
    /// The value (None: no robust value was found).
    pub value: Option<f64>,
    /// The verdict with it.
    pub robust: Option<Robust>,
    /// Simulated ‖e_k‖ on the actual plant from u_0 with it, k = 0..=max_iterations (error
    /// domain; the input domain's error is simulated too).
    pub errors: Vec<f64>,
    /// How the search went, in words.
    pub search: String,
}

/// What `ilc check` says about one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunCheck {
    /// The run's name.
    pub name: String,
    /// Its kind.
    pub kind: String,
    /// Which quantity the operator propagates (None: no fixed operator).
    pub domain: Option<Domain>,
    /// The interval for ‖M‖₂ on the actual plant.
    pub certificate: Certificate,
    /// ρ(M): asymptotic only (e_k → 0 eventually on this N), never a monotone guarantee.
    pub spectral_radius: Option<f64>,
    /// The verdict over `[uncertainty]`'s set (None: no set given).
    pub robust: Option<Robust>,
    /// With `--suggest`: the fastest robust parameter.
    pub suggestion: Option<Suggestion>,
}

/// How a run's operator depends on the plant.
enum Operator {
    /// The same update on every plant (model-based laws).
    Fixed(LinearUpdate),
    /// Re-probed on each plant (a fixed-step model-free law measures the plant).
    PerPlant,
    /// No fixed linear operator, and why.
    None(String),
}

/// A plant of the set, lifted.
struct Lifted {
    label: String,
    values: Vec<f64>,
    model: StateSpace,
    g: Mat<f64>,
}

/// The parts of a check that every run shares: the set's plants lifted once.
pub struct Checker<'a> {
    scenario: &'a Scenario,
    set: Option<&'a UncertaintySpec>,
    plants: Vec<Lifted>,
    weight: Option<Mat<f64>>,
    weight_norm: f64,
}

fn lift(sys: &StateSpace, steps: usize) -> Result<Mat<f64>> {
    Ok(DenseLifted::new(sys, steps, &vec![0.0; sys.n_states()])?
        .matrix()
        .to_owned())
}

impl<'a> Checker<'a> {
    /// Lifts the set's plants (the actual plant alone when there is no set).
    ///
    /// # Errors
    /// A plant that cannot be discretized or lifted.
    pub fn new(scenario: &'a Scenario) -> Result<Self> {
        let set = scenario.spec.uncertainty.as_deref();
        let steps = scenario.spec.steps;
        let mut plants = Vec::new();
        if let Some(set) = set {
            for p in &set.plants {
                let model = p.model.discrete(scenario.spec.dt)?;
                plants.push(Lifted {
                    label: p.label.clone(),
                    values: p.values.clone(),
                    g: lift(&model, steps)?,
                    model,
                });
            }
        }
        if plants.is_empty() && set.is_some() {
            plants.push(Lifted {
                label: "the actual plant".into(),
                values: Vec::new(),
                g: lift(&scenario.actual_model, steps)?,
                model: scenario.actual_model.clone(),
            });
        }
        let weight = match set.and_then(|s| s.weight.as_ref()) {
            Some(w) => Some(ilc_model::markov_toeplitz(w, steps, 0)?),
            None => None,
        };
        let weight_norm = match &weight {
            Some(w) => dense_norm(w.as_ref())?.upper,
            None => 0.0,
        };
        Ok(Self {
            scenario,
            set,
            plants,
            weight,
            weight_norm,
        })
    }

    /// Whether the scenario's lifted sizes allow dense operators.
    fn dense_size(&self) -> bool {
        self.scenario.certify_densely()
    }

    fn operator(&self, method: &dyn Method) -> Operator {
        let s = self.scenario;
        if s.nonlinear.is_some() {
            return Operator::None("the plant is nonlinear: there is no constant lifted G (the laws that run on it linearize along every trial; their convergence is local)".into());
        }
        if let Some(linear) = method.linear_part(s) {
            return match linear {
                Ok(l) => Operator::Fixed(l),
                Err(e) => Operator::None(format!("{e:#}")),
            };
        }
        let Runs::Law(learn) = method.runs() else {
            return Operator::None("no learning: nothing iterates".into());
        };
        let mut designed = match learn.law(&crate::methods::DesignModel::of(s)) {
            Ok(d) => d,
            Err(e) => return Operator::None(format!("the law cannot be designed: {e}")),
        };
        match LinearUpdate::probe(
            designed.law.as_mut(),
            s.nominal.n_inputs(),
            s.nominal.n_outputs(),
        ) {
            Ok(l) => Operator::Fixed(l),
            Err(ilc_laws::LawError::Unsupported(why)) if why.contains("measures the plant") => {
                Operator::PerPlant
            }
            Err(e) => Operator::None(e.to_string()),
        }
    }

    /// The update on `model` for a per-plant operator.
    fn probe_on(&self, method: &dyn Method, model: &StateSpace) -> Result<LinearUpdate> {
        let s = self.scenario;
        let Runs::Law(learn) = method.runs() else {
            return Err(anyhow!("no learning"));
        };
        let mut designed = learn.law(&crate::methods::DesignModel::of(s))?;
        let mut plant = SimulatedPlant::new(model, s.spec.steps, &vec![0.0; model.n_states()])?;
        Ok(LinearUpdate::probe_on(designed.law.as_mut(), &mut plant)?)
    }

    /// ‖M‖₂ on the actual plant, as a proved interval where the operator is known.
    fn actual_certificate(
        &self,
        method: &dyn Method,
        op: &Operator,
    ) -> (Option<Domain>, Certificate, Option<f64>) {
        let s = self.scenario;
        if let (Some(gamma), false) = (method.model_inverse_gain(), self.dense_size()) {
            return match self.toeplitz_qp(gamma) {
                Ok((c, rho)) => (Some(Domain::Error), c, Some(rho)),
                Err(e) => (
                    Some(Domain::Error),
                    Certificate::none(format!("{e:#}")),
                    None,
                ),
            };
        }
        let update = match op {
            Operator::None(why) => return (None, Certificate::none(why.clone()), None),
            _ if !self.dense_size() => {
                return (
                    None,
                    Certificate::none(format!(
                        "N·m = {} > {EXACT_MAX}: the law's operator is probed densely only up to {EXACT_MAX} rows (pass --exact-certificates)",
                        s.nominal.n_inputs()
                    )),
                    None,
                )
            }
            Operator::Fixed(u) => Ok(u.clone()),
            Operator::PerPlant => self.probe_on(method, &s.actual_model),
        };
        let update = match update {
            Ok(u) => u,
            Err(e) => return (None, Certificate::none(format!("{e:#}")), None),
        };
        let g = match lift(&s.actual_model, s.spec.steps) {
            Ok(g) => g,
            Err(e) => return (None, Certificate::none(format!("{e:#}")), None),
        };
        let (domain, m) = update.iteration(g.as_ref());
        let mut c = match dense_norm(m.as_ref()) {
            Ok(c) => c,
            Err(e) => return (Some(domain), Certificate::none(e.to_string()), None),
        };
        let mut rho = None;
        if method.model_inverse_gain().is_some() {
            // Block-Toeplitz: the ℓ₁ bound holds at every N, and ρ is the diagonal block's.
            if let Ok((t, r)) = self.toeplitz_qp(method.model_inverse_gain().unwrap_or(1.0)) {
                c = c.intersect(t);
                rho = Some(r);
            }
        }
        (Some(domain), c, rho)
    }

    /// ILC-QP's I − γ G_a G_n⁻¹ without a dense matrix: its first block column (one
    /// plant inversion and one simulation per input channel) gives the ℓ₁ bound, Lanczos the
    /// lower end, the diagonal block ρ.
    fn toeplitz_qp(&self, gamma: f64) -> Result<(Certificate, f64)> {
        use ilc_model::StateSpaceLifted;
        let s = self.scenario;
        let n = s.spec.steps;
        let (p, m) = (s.nominal_model.n_outputs(), s.nominal_model.n_inputs());
        if p != m {
            return Err(anyhow!(
                "the operator needs a square G ({p} outputs, {m} inputs)"
            ));
        }
        let zeros = |sys: &StateSpace| vec![0.0; sys.n_states()];
        let ga = StateSpaceLifted::new(&s.actual_model, n, &zeros(&s.actual_model))?;
        let gn = StateSpaceLifted::new(&s.nominal_model, n, &zeros(&s.nominal_model))?;
        let mut inv = ilc_laws::inverse::InverseOperator::new(&s.nominal_model, n)?;
        let mut blocks = vec![Mat::<f64>::zeros(p, m); n];
        let (mut e, mut x, mut y) = (vec![0.0; n * p], vec![0.0; n * m], vec![0.0; n * p]);
        let mut residual2 = 0.0;
        for j in 0..m {
            e.fill(0.0);
            e[j] = 1.0;
            inv.solve(&e, &mut x);
            // The recursion's residual G_n x − e_j bounds the column's error a posteriori:
            // G_a (x − G_n⁻¹e_j) = γ⁻¹(I − M)(G_n x − e_j).
            gn.apply(&x, &mut y)?;
            residual2 += y
                .iter()
                .zip(&e)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>();
            ga.apply(&x, &mut y)?;
            for (k, block) in blocks.iter_mut().enumerate() {
                for i in 0..p {
                    block[(i, j)] = e[k * p + i] - gamma * y[k * p + i];
                }
            }
        }
        let mut c = toeplitz_bound(&blocks)?;
        // Σ_k ‖δm_k‖ ≤ √N·‖δ(first block column)‖_F ≤ √N·(1 + ‖M‖)·‖residual‖.
        let formation = (n as f64).sqrt() * (1.0 + c.upper) * residual2.sqrt();
        c.upper += formation;
        c.method = format!(
            "{} + {formation:.1e} for the round-off of G_n⁻¹ (a posteriori, from the inversion's residual)",
            c.method
        );
        let rho = blocks[0]
            .eigenvalues()
            .map_err(|_| anyhow!("eigenvalues of the diagonal block"))?
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        if (gamma - 1.0).abs() < f64::EPSILON {
            if let Ok((k, _)) = s.lanczos_contraction() {
                c = c.intersect(Certificate {
                    kind: BoundKind::Estimate,
                    lower: k.norm,
                    upper: f64::INFINITY,
                    method: "Golub–Kahan–Lanczos (a Ritz value: a lower end)".into(),
                });
            }
        }
        Ok((c, rho))
    }

    /// The verdict of `method` over the set (None without `[uncertainty]`); `fast`: decide
    /// only whether it is robust (Cholesky tests, no witness), for the suggestion's search.
    fn robust(&self, method: &dyn Method, op: &Operator, fast: bool) -> Option<Robust> {
        let set = self.set?;
        let basis = match (set.ranges.is_empty(), self.plants.len()) {
            (true, n) => format!("{n} plant(s), each a proved bound"),
            (false, n) => format!(
                "{n} plants: a {}-point grid on the box (corners included), each a proved bound; between the grid points the box is not proved",
                set.grid
            ),
        } + if self.weight.is_some() { ", with W's term ‖T_W‖·‖G B‖ for every ‖Δ‖∞ ≤ 1" } else { "" };
        let unknown = |reason: String| Robust {
            robust: None,
            reason,
            basis: basis.clone(),
            worst_upper: f64::INFINITY,
            worst_plant: String::new(),
            witness: None,
        };
        if let Operator::None(why) = op {
            return Some(unknown(format!("no fixed linear operator: {why}")));
        }
        let mut worst = (f64::NEG_INFINITY, 0usize);
        // (growth, plant, the sign of Δ = ±1 when the weight's plant (1 ± W)P grows).
        let mut growth: Option<(f64, usize, Option<f64>)> = None;
        for (i, plant) in self.plants.iter().enumerate() {
            let update = match op {
                Operator::Fixed(u) => u.clone(),
                Operator::PerPlant => match self.probe_on(method, &plant.model) {
                    Ok(u) => u,
                    Err(e) => return Some(unknown(format!("{e:#}"))),
                },
                Operator::None(_) => unreachable!("handled above"),
            };
            let (domain, m) = update.iteration(plant.g.as_ref());
            let term = self.weight_term(&update, domain, plant.g.as_ref());
            if fast {
                if !(term < 1.0 && norm_at_most(m.as_ref(), 1.0 - term)) {
                    return Some(unknown(format!("not proved on {}", plant.label)));
                }
                continue;
            }
            let c = match dense_norm(m.as_ref()) {
                Ok(c) => c,
                Err(e) => return Some(unknown(format!("{}: {e}", plant.label))),
            };
            let upper = c.upper + term;
            if upper > worst.0 {
                worst = (upper, i);
            }
            if c.lower > 1.0 && growth.is_none_or(|(g, _, _)| c.lower > g) {
                growth = Some((c.lower, i, None));
            }
            if let (Some(weight), None) = (&self.weight, growth) {
                // Δ = ±1 (a stable Δ with ‖Δ‖∞ = 1): plants (1 ± W)P of the set.
                let w = weight * &plant.g;
                for sign in [1.0, -1.0] {
                    let g = &plant.g + faer::Scale(sign) * &w;
                    let (_, mw) = update.iteration(g.as_ref());
                    if let Ok(cw) = dense_norm(mw.as_ref()) {
                        if cw.lower > 1.0 && growth.is_none_or(|(g, _, _)| cw.lower > g) {
                            growth = Some((cw.lower, i, Some(sign)));
                        }
                    }
                }
            }
        }
        if fast {
            return Some(Robust {
                robust: Some(true),
                reason: "proved ≤ 1 on every plant".into(),
                basis,
                worst_upper: 1.0,
                worst_plant: String::new(),
                witness: None,
            });
        }
        let worst_plant = self.plants[worst.1].label.clone();
        if let Some((g, i, sign)) = growth {
            let witness = self.witness(op, method, i, g, sign);
            let domain_word = match op {
                Operator::Fixed(u) if u.input.is_some() => {
                    "the input's distance to its fixed point"
                }
                _ => "the error",
            };
            return Some(Robust {
                robust: Some(false),
                reason: format!(
                    "{domain_word} grows on {}: by a factor {g:.6} in one trial from its worst direction{}",
                    witness.as_ref().map_or(self.plants[i].label.as_str(), |w| w.plant.as_str()),
                    witness
                        .as_ref()
                        .and_then(|w| w.from_u0.last().map(|last| format!(
                            "; from this config's u_0, ‖e‖₂ {:.4} → {:.4e} after {} trials (simulated)",
                            w.from_u0[0],
                            last,
                            w.from_u0.len() - 1
                        )))
                        .unwrap_or_default()
                ),
                basis,
                worst_upper: worst.0,
                worst_plant,
                witness,
            });
        }
        let is_input = matches!(op, Operator::Fixed(u) if u.input.is_some());
        if worst.0 <= 1.0 {
            let what = if is_input {
                "the input converges monotonically to its fixed point (‖u_k − u_∞‖ never grows); the error at that fixed point is not bounded by this"
            } else {
                "the error never grows"
            };
            let rate = if worst.0 < 1.0 - 1e-6 {
                format!(
                    "; it contracts by ≤ {:.6} per trial on every plant",
                    worst.0
                )
            } else {
                format!(
                    "; no uniform contraction: ‖M‖₂ = 1 − {:.1e} at most (directions it barely updates, e.g. near the sampling zero)",
                    1.0 - worst.0
                )
            };
            return Some(Robust {
                robust: Some(true),
                reason: format!("{what} on every plant of the set's grid: ‖M‖₂ ≤ {:.6} (at {worst_plant}){rate}", worst.0),
                basis,
                worst_upper: worst.0,
                worst_plant,
                witness: None,
            });
        }
        Some(Robust {
            robust: None,
            reason: format!(
                "marginal: the proved bound {:.8} at {worst_plant} is above 1, but no plant of the grid was found on which it grows{}",
                worst.0,
                if self.weight.is_some() { " (the weight's term is a bound, not a plant)" } else { " (within round-off of 1)" }
            ),
            basis,
            worst_upper: worst.0,
            worst_plant,
            witness: None,
        })
    }

    /// The weight's worst-case addition to ‖M‖₂: ‖T_W‖·‖G B‖ (error domain), ‖B T_W‖·‖G‖
    /// (input domain); 0 without a weight.
    fn weight_term(&self, u: &LinearUpdate, domain: Domain, g: MatRef<'_, f64>) -> f64 {
        let Some(w) = &self.weight else { return 0.0 };
        let norm = |m: Mat<f64>| dense_norm(m.as_ref()).map_or(f64::INFINITY, |c| c.upper);
        match domain {
            Domain::Error => self.weight_norm * norm(g * &u.error),
            Domain::Input => norm(&u.error * w) * norm(g.to_owned()),
        }
    }

    fn witness(
        &self,
        op: &Operator,
        method: &dyn Method,
        i: usize,
        growth: f64,
        sign: Option<f64>,
    ) -> Option<Witness> {
        let plant = &self.plants[i];
        let update = match op {
            Operator::Fixed(u) => u.clone(),
            Operator::PerPlant => self.probe_on(method, &plant.model).ok()?,
            Operator::None(_) => return None,
        };
        let g = match (sign, &self.weight) {
            (Some(sign), Some(w)) => &plant.g + faer::Scale(sign) * (w * &plant.g),
            _ => plant.g.clone(),
        };
        let (domain, m) = update.iteration(g.as_ref());
        let svd = m.thin_svd().ok()?;
        let v: Vec<f64> = (0..m.ncols()).map(|r| svd.V()[(r, 0)]).collect();
        let from_worst = iterate(m.as_ref(), &v, 20);
        let from_u0 = match (domain, sign) {
            (Domain::Error, None) => self
                .initial_error(plant)
                .map(|e| iterate(m.as_ref(), &e, 50))
                .unwrap_or_default(),
            _ => Vec::new(),
        };
        Some(Witness {
            plant: match sign {
                Some(sign) => format!(
                    "(1 {} W)·({})",
                    if sign > 0.0 { "+" } else { "−" },
                    plant.label
                ),
                None => plant.label.clone(),
            },
            values: plant.values.clone(),
            delta: sign,
            growth,
            from_worst,
            from_u0,
        })
    }

    /// e_0 = y_ref − y(u_0) on `plant` from rest.
    fn initial_error(&self, plant: &Lifted) -> Option<Vec<f64>> {
        let s = self.scenario;
        let u0 = &s.initial.u0;
        let x0 = if plant.model.n_states() == s.x0.len() {
            s.x0.clone()
        } else {
            vec![0.0; plant.model.n_states()]
        };
        let mut sim = SimulatedPlant::new(&plant.model, s.spec.steps, &x0).ok()?;
        let mut y = vec![0.0; sim.n_outputs()];
        sim.run(u0, &mut y).ok()?;
        Some(
            s.reference
                .lifted()
                .iter()
                .zip(&y)
                .map(|(r, y)| r - y)
                .collect(),
        )
    }

    /// Checks one run.
    pub fn check(&self, run: &RunSpec, suggest: bool, raw: Option<&Retune<'_>>) -> RunCheck {
        let method = run.method.as_ref();
        let own = if self.scenario.reference.selection().is_some() {
            // A points task iterates the point errors only: its operator is points × points.
            Some(crate::methods::points::certificate(self.scenario, method))
        } else {
            method.own_certificate(self.scenario)
        };
        if let Some((domain, certificate, spectral_radius)) = own {
            return RunCheck {
                name: run.name.clone(),
                kind: method.kind().to_string(),
                domain,
                certificate,
                spectral_radius,
                robust: self.set.map(|_| Robust {
                    robust: None,
                    reason: "not checked for this run (the set's operators are those of a whole-trajectory law)".into(),
                    basis: String::new(),
                    worst_upper: f64::INFINITY,
                    worst_plant: String::new(),
                    witness: None,
                }),
                suggestion: None,
            };
        }
        // Beyond the dense size no law is designed or probed (a dense G at N·m = 2·10⁴ is
        // 3 GB); ILC-QP's bound needs neither.
        let op = if self.dense_size() {
            self.operator(method)
        } else {
            Operator::None(format!(
                "N·m = {} > {EXACT_MAX}: the law's operator is probed densely only up to {EXACT_MAX} rows (pass --exact-certificates)",
                self.scenario.nominal.n_inputs()
            ))
        };
        let (domain, certificate, spectral_radius) = self.actual_certificate(method, &op);
        let robust = if self.dense_size() {
            self.robust(method, &op, false)
        } else {
            self.set.map(|_| Robust {
                robust: None,
                reason: format!("N·m = {} > {EXACT_MAX}: the set's operators are checked densely only up to {EXACT_MAX} rows (pass --exact-certificates)", self.scenario.nominal.n_inputs()),
                basis: String::new(),
                worst_upper: f64::INFINITY,
                worst_plant: String::new(),
                witness: None,
            })
        };
        let suggestion = match (suggest, raw, &robust) {
            (true, Some(raw), Some(_)) => self.suggest(run, raw),
            _ => None,
        };
        RunCheck {
            name: run.name.clone(),
            kind: method.kind().to_string(),
            domain,
            certificate,
            spectral_radius,
            robust,
            suggestion,
        }
    }

    fn suggest(&self, run: &RunSpec, raw: &Retune<'_>) -> Option<Suggestion> {
        let tunable = TUNABLE.iter().find(|t| t.kind == run.method.kind())?;
        let start = raw
            .value(tunable.key)
            .filter(|v| *v > 0.0)
            .unwrap_or(tunable.default);
        let mut evaluations = 0;
        let mut is_robust = |v: f64| -> bool {
            evaluations += 1;
            raw.method(tunable.key, v).is_some_and(|m| {
                let op = self.operator(m.as_ref());
                self.robust(m.as_ref(), &op, true).and_then(|r| r.robust) == Some(true)
            })
        };
        // Faster is smaller (r) or larger (a gain); move by decades, then bisect in log.
        let toward_fast = |v: f64, f: f64| {
            if tunable.smaller_is_faster {
                v / f
            } else {
                (v * f).min(tunable.max)
            }
        };
        let toward_safe = |v: f64, f: f64| {
            if tunable.smaller_is_faster {
                v * f
            } else {
                v / f
            }
        };
        let (mut safe, mut fast);
        if is_robust(start) {
            safe = start;
            fast = toward_fast(start, 10.0);
            let mut steps = 0;
            while is_robust(fast) {
                safe = fast;
                steps += 1;
                if steps >= 8 || fast >= tunable.max {
                    break;
                }
                fast = toward_fast(fast, 10.0);
            }
        } else {
            fast = start;
            safe = toward_safe(start, 10.0);
            let mut steps = 0;
            while !is_robust(safe) {
                fast = safe;
                steps += 1;
                if steps >= 10 {
                    return Some(Suggestion {
                        key: tunable.key.to_string(),
                        value: None,
                        robust: None,
                        errors: Vec::new(),
                        search: format!(
                            "no value of {} within 10 decades of {start} is proved robust on the set ({evaluations} verdicts)",
                            tunable.key
                        ),
                    });
                }
                safe = toward_safe(safe, 10.0);
            }
        }
        for _ in 0..7 {
            if (safe - fast).abs() <= 1e-12 * safe.abs() {
                break;
            }
            let mid = (safe * fast).sqrt();
            if is_robust(mid) {
                safe = mid;
            } else {
                fast = mid;
            }
        }
        // Two significant digits, rounded towards safety.
        let value = round_safe(safe, tunable.smaller_is_faster);
        let method = raw.method(tunable.key, value)?;
        let op = self.operator(method.as_ref());
        let robust = self.robust(method.as_ref(), &op, false)?;
        let errors = match &op {
            Operator::Fixed(u) => self.simulate_actual(u, run.stop.max_iterations),
            _ => Vec::new(),
        };
        Some(Suggestion {
            key: tunable.key.to_string(),
            value: Some(value),
            robust: Some(robust),
            errors,
            search: format!(
                "the {} robust {} found in {evaluations} verdicts from {start:e} ({}; the value rounded to 2 digits towards safety)",
                if tunable.smaller_is_faster { "smallest" } else { "largest" },
                tunable.key,
                tunable.better
            ),
        })
    }

    /// ‖e_k‖ of the linear law on the actual plant from u_0, k = 0..=iterations.
    fn simulate_actual(&self, u: &LinearUpdate, iterations: usize) -> Vec<f64> {
        let s = self.scenario;
        let Ok(g) = lift(&s.actual_model, s.spec.steps) else {
            return Vec::new();
        };
        let Some(e0) = self.initial_error(&Lifted {
            label: String::new(),
            values: Vec::new(),
            model: s.actual_model.clone(),
            g: Mat::zeros(0, 0),
        }) else {
            return Vec::new();
        };
        let mut uk = s.initial.u0.clone();
        let mut e = e0.clone();
        let mut out = vec![norm2(&e)];
        for _ in 0..iterations {
            let next = match &u.input {
                None => &u.error * col(&e),
                Some(a) => a * col(&uk) + &u.error * col(&e),
            };
            let du: Vec<f64> = match &u.input {
                None => (0..uk.len()).map(|i| next[(i, 0)]).collect(),
                Some(_) => (0..uk.len()).map(|i| next[(i, 0)] - uk[i]).collect(),
            };
            let dy = &g * col(&du);
            for (i, ei) in e.iter_mut().enumerate() {
                *ei -= dy[(i, 0)];
            }
            for (ui, d) in uk.iter_mut().zip(&du) {
                *ui += d;
            }
            out.push(norm2(&e));
        }
        out
    }
}

fn col(v: &[f64]) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(v, v.len(), 1)
}

fn norm2(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// ‖M^k v‖₂, k = 0..=steps.
fn iterate(m: MatRef<'_, f64>, v: &[f64], steps: usize) -> Vec<f64> {
    let mut x = col(v).to_owned();
    let mut out = vec![x.norm_l2()];
    for _ in 0..steps {
        x = m * &x;
        out.push(x.norm_l2());
    }
    out
}

/// `v` to two significant digits, rounded up (`up`) or down; parsed back from its decimal
/// text so that it prints as written (1.8e-8, not 1.8000000000000002e-8).
fn round_safe(v: f64, up: bool) -> f64 {
    let e = v.abs().log10().floor() as i32 - 1;
    let q = v / 10f64.powi(e);
    let q = if up { q.ceil() } else { q.floor() };
    format!("{q}e{e}").parse().unwrap_or(v)
}

/// A run's parameter that `--suggest` tunes.
struct Tunable {
    kind: &'static str,
    key: &'static str,
    /// Where the search starts when the run does not set the key (or sets it to 0).
    default: f64,
    /// Whether a smaller value is the better one (the search's direction).
    smaller_is_faster: bool,
    max: f64,
    /// Why that direction, for the output.
    better: &'static str,
}

/// Norm-optimal ILC is tuned by its `effort` ρ (Norrlöf's ‖u_{k+1}‖² term), not by r: where
/// the model error's phase passes 90° (near the sampling zero) no r keeps the error from
/// growing, while ρ > 0 makes the *input* iteration contract there by r/(r + ρ); the smallest
/// robust ρ biases the fixed point least.
const TUNABLE: &[Tunable] = &[
    Tunable {
        kind: "norm_optimal",
        key: "effort",
        default: 1e-10,
        smaller_is_faster: true,
        max: f64::INFINITY,
        better: "a smaller effort biases the fixed point less",
    },
    Tunable {
        kind: "lqr",
        key: "r",
        default: 1.0,
        smaller_is_faster: true,
        max: f64::INFINITY,
        better: "a smaller r learns faster",
    },
    Tunable {
        kind: "qp",
        key: "gain",
        default: 1.0,
        smaller_is_faster: false,
        max: 1.0,
        better: "a larger gain learns faster",
    },
    Tunable {
        kind: "filter",
        key: "gamma",
        default: 1.0,
        smaller_is_faster: false,
        max: 1.0,
        better: "a larger gamma learns faster",
    },
];

/// A run's table as written, to build it again with one key changed.
pub struct Retune<'a> {
    /// The `[[run]]` table.
    pub table: &'a toml::Table,
    /// The config's source (for located errors, which a valid table does not produce).
    pub source: &'a crate::source::Source,
    /// The dimensions the methods are checked against.
    pub dims: crate::methods::Dims,
}

impl Retune<'_> {
    fn value(&self, key: &str) -> Option<f64> {
        match self.table.get(key)? {
            toml::Value::Float(f) => Some(*f),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        }
    }
    fn method(&self, key: &str, value: f64) -> Option<std::sync::Arc<dyn Method>> {
        let mut t = self.table.clone();
        for k in crate::methods::COMMON_KEYS.iter().filter(|k| **k != "kind") {
            t.remove(*k);
        }
        t.insert(key.to_string(), toml::Value::Float(value));
        let ctx = crate::check::Ctx::new(self.source);
        crate::methods::parse(&ctx, &crate::source::KeyPath::root(), t, self.dims).ok()
    }
}
