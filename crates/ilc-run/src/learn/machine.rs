//! The machine as a [`Plant`]: a replay of the trials recorded in an `ilc learn` folder that
//! stops the trial loop at the first experiment not yet measured, and remembers what it asked.
//!
//! The laws are deterministic, so re-running the run's trial loop on the recorded outputs
//! asks for the recorded inputs again, in the same order. The first call without a recorded
//! output is the next experiment. Whether it is the next trial u_{k+1} or an extra
//! experiment of the update (the model-free gradient's probe) is known only from what the
//! loop does next: [`TrialLoop`](ilc_laws::TrialLoop) reports a trial (`observe`) right after
//! running it, while a law's own experiment is followed by more work of the update. So the
//! replay answers the unknown experiment with y = r (e = 0) and watches: a report next means
//! a trial (and e = 0 ends the loop as converged, which the caller discards), another call or
//! the end of the loop means a probe.
use ilc_model::{Plant, PlantError};
use std::cell::RefCell;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

thread_local! {
    static MACHINE: RefCell<Option<Box<dyn Plant>>> = const { RefCell::new(None) };
}

/// Runs `f` with `plant` standing in for the scenario's simulated actual plant in the next
/// learning-law run on this thread ([`crate::methods::learn_with`] takes it).
pub fn with_machine<R>(plant: Box<dyn Plant>, f: impl FnOnce() -> R) -> R {
    MACHINE.with(|m| *m.borrow_mut() = Some(plant));
    let out = f();
    MACHINE.with(|m| m.borrow_mut().take());
    out
}

/// The plant set by [`with_machine`] on this thread, if any (taken: used once).
pub fn take_machine() -> Option<Box<dyn Plant>> {
    MACHINE.with(|m| m.borrow_mut().take())
}

/// What an experiment is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Label {
    /// Trial k of the loop (input `u_k`, output `y_k`).
    Trial(usize),
    /// Extra experiment j of update k (input `probe_k[_j]`, output `y_probe_k[_j]`).
    Probe(usize, usize),
}

impl Label {
    /// The input file's stem, e.g. `u_003` or `probe_003` (`probe_003_1` for a second one).
    pub fn input_stem(self) -> String {
        match self {
            Label::Trial(k) => format!("u_{k:03}"),
            Label::Probe(k, 0) => format!("probe_{k:03}"),
            Label::Probe(k, j) => format!("probe_{k:03}_{j}"),
        }
    }
    /// The output file's stem, e.g. `y_003` or `y_probe_003`.
    pub fn output_stem(self) -> String {
        format!("y_{}", self.input_stem().trim_start_matches("u_"))
    }
    /// Parses an input stem back.
    pub fn from_input_stem(stem: &str) -> Option<Self> {
        if let Some(k) = stem.strip_prefix("u_") {
            return digits(k).map(Label::Trial);
        }
        let rest = stem.strip_prefix("probe_")?;
        match rest.split_once('_') {
            None => digits(rest).map(|k| Label::Probe(k, 0)),
            Some((k, j)) => {
                let j: usize = j.parse().ok().filter(|&j| j > 0)?;
                Some(Label::Probe(digits(k)?, j))
            }
        }
    }
}

fn digits(s: &str) -> Option<usize> {
    (s.len() >= 3 && s.bytes().all(|b| b.is_ascii_digit()))
        .then(|| s.parse().ok())
        .flatten()
}

/// A recorded experiment: the input written, and the output measured (if it is there yet).
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// The lifted input as written in the input file.
    pub u: Vec<f64>,
    /// The lifted measured output.
    pub y: Option<Vec<f64>>,
}

/// The experiment the replay stopped at.
#[derive(Debug, Clone, PartialEq)]
pub struct Pending {
    /// What it is (None while the replay has not seen what follows).
    pub label: Option<Label>,
    /// Its label if it is a trial.
    trial: Label,
    /// Its label if it is a probe.
    probe: Label,
    /// Its input, as the law computed it.
    pub u: Vec<f64>,
    /// Whether its input file is in the folder already (only its output is missing).
    pub recorded: bool,
}

/// What the replay saw.
#[derive(Debug, Default)]
pub struct Log {
    /// ‖e_k‖₂ of the measured trials, as reported.
    pub errors: Vec<f64>,
    /// Experiments served from recorded outputs.
    pub served: usize,
    /// The first experiment without a recorded output.
    pub pending: Option<Pending>,
    /// A recorded input the law no longer asks for (the folder was edited, or the law
    /// changed): the message.
    pub mismatch: Option<String>,
    probes_since: usize,
}

impl Log {
    /// The pending experiment's label, once the loop has ended.
    pub fn pending_label(&self) -> Option<Label> {
        self.pending.as_ref().map(|p| p.label.unwrap_or(p.probe))
    }
}

/// The shared replay state (the plant and the loop's `observe` both write it).
pub type Shared = Arc<Mutex<Log>>;

/// Locks the log (a panic elsewhere cannot leave it half-updated: every update is one
/// assignment, so a poisoned lock is still consistent).
pub fn lock(log: &Shared) -> MutexGuard<'_, Log> {
    log.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The recorded experiments of a folder, replayed as a plant.
#[derive(Debug)]
pub struct Replay {
    /// Trials, by k.
    pub trials: Vec<Recorded>,
    /// Probes, by (k, j).
    pub probes: std::collections::BTreeMap<(usize, usize), Recorded>,
    /// y = r, the answer to the unknown experiment.
    pub reference: Vec<f64>,
    /// Lifted input length.
    pub n_inputs: usize,
    /// Relative tolerance of the comparison of a recorded input with the law's (the
    /// folder may have been copied to a computer whose floating point rounds differently).
    pub tolerance: f64,
    /// What was seen.
    pub log: Shared,
}

/// The error that stops the loop at the pending experiment.
const AWAITING: &str = "awaiting a measured output";

fn stop(msg: &str) -> PlantError {
    PlantError::trial(msg.to_string())
}

/// max |a − b| / max(1, max |b|).
fn relative_gap(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

impl Replay {
    /// Observes trial `k`'s error (the loop's callback).
    pub fn observe(log: &Shared, k: usize, e: f64) {
        let mut log = lock(log);
        if let Some(p) = log.pending.as_mut() {
            // The unknown experiment was a trial: its (fake) error is not a measurement.
            if p.label.is_none() {
                p.label = Some(p.trial);
            }
            return;
        }
        debug_assert_eq!(k, log.errors.len());
        log.errors.push(e);
        log.probes_since = 0;
    }

    fn serve(
        &self,
        log: &mut Log,
        label: Label,
        rec: &Recorded,
        u: &[f64],
        y: &mut [f64],
    ) -> Result<(), PlantError> {
        let gap = relative_gap(u, &rec.u);
        if gap > self.tolerance || u.len() != rec.u.len() {
            log.mismatch = Some(format!(
                "{}.csv is not the input the law computes now (relative difference {gap:.1e}): the folder was edited, or this ilc computes differently; start a new folder with `ilc learn init`",
                label.input_stem()
            ));
            return Err(stop("recorded input differs"));
        }
        match &rec.y {
            Some(out) => {
                y.copy_from_slice(out);
                log.served += 1;
                if let Label::Probe(..) = label {
                    log.probes_since += 1;
                }
                Ok(())
            }
            None => {
                log.pending = Some(Pending {
                    label: Some(label),
                    trial: label,
                    probe: label,
                    u: u.to_vec(),
                    recorded: true,
                });
                Err(stop(AWAITING))
            }
        }
    }
}

impl Plant for Replay {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        self.reference.len()
    }
    fn run(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), PlantError> {
        if u.len() != self.n_inputs || y.len() != self.reference.len() {
            return Err(PlantError::trial(format!(
                "replay: input {} (expected {}), output {} (expected {})",
                u.len(),
                self.n_inputs,
                y.len(),
                self.reference.len()
            )));
        }
        let log = Arc::clone(&self.log);
        let mut log = lock(&log);
        if let Some(p) = log.pending.as_mut() {
            // A call after the unknown experiment: it was the update's own experiment.
            if p.label.is_none() {
                p.label = Some(p.probe);
            }
            return Err(stop(AWAITING));
        }
        let k = log.errors.len();
        let probe = (k.saturating_sub(1), log.probes_since);
        if k > 0 {
            if let Some(rec) = self.probes.get(&probe) {
                return self.serve(&mut log, Label::Probe(probe.0, probe.1), rec, u, y);
            }
        }
        if let Some(rec) = self.trials.get(k) {
            return self.serve(&mut log, Label::Trial(k), rec, u, y);
        }
        log.pending = Some(Pending {
            label: (k == 0).then_some(Label::Trial(0)),
            trial: Label::Trial(k),
            probe: Label::Probe(probe.0, probe.1),
            u: u.to_vec(),
            recorded: false,
        });
        if k == 0 {
            // Before the first trial there is no update: it can only be u_0.
            return Err(stop(AWAITING));
        }
        y.copy_from_slice(&self.reference);
        Ok(())
    }
    fn trials(&self) -> usize {
        lock(&self.log).served
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stems_round_trip() {
        for l in [
            Label::Trial(0),
            Label::Trial(1234),
            Label::Probe(7, 0),
            Label::Probe(7, 2),
        ] {
            assert_eq!(Label::from_input_stem(&l.input_stem()), Some(l));
        }
        assert_eq!(Label::Trial(3).output_stem(), "y_003");
        assert_eq!(Label::Probe(3, 0).output_stem(), "y_probe_003");
        assert_eq!(Label::from_input_stem("u_3"), None);
        assert_eq!(Label::from_input_stem("probe_003_0"), None);
        assert_eq!(Label::from_input_stem("v_003"), None);
    }
}
