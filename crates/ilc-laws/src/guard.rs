//! Guards for a machine: what the trial loop enforces before it hands an input to the machine
//! (an actuator limit, a limit on the change between trials), and a stopping rule fit for
//! hardware (stop at the first sustained growth of the error, hand back the best input).
//!
//! A law designs with a model; the machine is not the model. On a robot with 20 ms of actuator
//! lag the seed's ILC-QP improves for two trials and then grows by 20× per trial, and its
//! inputs reach 10¹¹ N long before the loop's `divergence_factor` (10⁸ × ‖e₀‖) notices. The
//! guard sits between every law and the machine, whatever the law:
//!
//! - **Input limit.** No component of an input handed to the machine (a trial's or a law's
//!   extra experiment's) exceeds `input_limit`. A component beyond it is *clipped* to the limit
//!   and the clipping is recorded ([`Clipped`]: which experiment, how many samples, the largest
//!   |u| the law asked for). The law then learns from what the machine really ran: the loop
//!   holds the clipped input as u_k, so the next update starts from it (a law that remembers
//!   its own inputs, such as the Barzilai–Borwein gradient, sees the clipped one too). An
//!   initial input beyond the limit is refused ([`LawError::OutsideBounds`]).
//! - **Change between trials.** With `max_input_change`, each sample of u_{k+1} stays within
//!   ±`max_input_change` of u_k's (an extra experiment's, of the trial it belongs to); applied
//!   before the limit, so both hold.
//! - **Divergence fit for hardware** ([`Divergence`]): a *strike* is a trial whose ‖e‖₂ is
//!   above the previous trial's *and* either above `growth` × the best so far or above
//!   1.1 ‖e₀‖ (worse than where the machine started). The loop stops with
//!   [`Status::Diverging`](crate::Status::Diverging) after `patience` strikes in a row, or
//!   after two in a row once ‖e‖₂ is above 1.1 ‖e₀‖, or when `window` trials in a row stayed
//!   above `growth` × the best (stuck far from it, growing or not: the D² law on the MuJoCo
//!   robot swings between 4.6 and 16 after a best of 0.70). A healthy non-monotone law survives it: the
//!   BB gradient on the seed (`ilc run configs/seed.toml`) spikes to 146× its best, for up to
//!   seven trials above twice its best, but never grows for three trials in a row above twice
//!   its best, nor twice in a row past ‖e₀‖. The loop then hands back the best input
//!   measured so far ([`Outcome::next_input`](crate::Outcome::next_input)), as it is: with
//!   `max_input_change`, its change from the last input run may exceed the limit (the
//!   machine should approach it in steps).
//! - **Finite inputs.** Whenever the guard is active, an input with a non-finite component
//!   is never handed over: u₀ is refused, a trial's ends the loop as failed, a probe's fails
//!   the update.
//!
//! ```
//! use ilc_laws::guard::{Divergence, Guard};
//! let guard = Guard::machine(Some(vec![2.0]));
//! assert_eq!(guard.divergence, Some(Divergence::default()));
//! let mut u = vec![0.5, -3.0, 2.5, 1.0];
//! let clipped = guard.apply(None, &mut u);
//! assert_eq!(u, [0.5, -2.0, 2.0, 1.0]);
//! assert_eq!((clipped.beyond_limit, clipped.max_requested), (2, 3.0));
//! # Ok::<(), ilc_laws::LawError>(())
//! ```
use crate::{Experiment, LawError};
use serde::{Deserialize, Serialize};

/// The guards of a loop on a machine. `Guard::default()` guards nothing (a simulation);
/// [`Guard::machine`] is what a machine gets by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Guard {
    /// |u| per component ≤ this (one number, or one per input channel: entry `i % len` bounds
    /// component i of a time-major input); None: no limit.
    pub input_limit: Option<Vec<f64>>,
    /// |u_{k+1} − u_k| per component ≤ this (one number, or one per input channel).
    pub max_input_change: Option<Vec<f64>>,
    /// The stopping rule for sustained growth; None: only the loop's `divergence_factor`.
    pub divergence: Option<Divergence>,
}

/// When the error's growth is sustained (see the [module](self) documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    /// A strike is a trial with ‖e‖₂ above the previous one and above growth × the best so
    /// far (or above 1.1 ‖e₀‖). > 1.
    pub growth: f64,
    /// Strikes in a row that stop the loop (two suffice once ‖e‖₂ > 1.1 ‖e₀‖). ≥ 1.
    pub patience: usize,
    /// Trials in a row above growth × the best that stop the loop even when the error does
    /// not grow (stuck far from its best). ≥ 1.
    #[serde(default = "Divergence::default_window")]
    pub window: usize,
}

impl Divergence {
    /// The default `growth`: twice the best error so far.
    pub const DEFAULT_GROWTH: f64 = 2.0;
    /// The default `patience`: three growing trials in a row.
    pub const DEFAULT_PATIENCE: usize = 3;
    /// The default `window`: twenty trials in a row above twice the best (the BB gradient on
    /// the seed stays there for up to 14 in a row, from the closed-form u₀ of the tests, 7
    /// from the collocation's; the laws that degrade on robot-lag and the MuJoCo robot stay
    /// there for 35 or more).
    pub const DEFAULT_WINDOW: usize = 20;

    fn default_window() -> usize {
        Self::DEFAULT_WINDOW
    }
    /// "Worse than where the machine started" is ‖e‖₂ > 1.1 ‖e₀‖: a margin, so that a run
    /// started from an input already learned is not stopped by two noisy trials just above it.
    pub const START_MARGIN: f64 = 1.1;

    /// The strikes in a row and the trials in a row above growth × best after the trial with
    /// error `error` (after `strikes` and `above` of them; previous error `previous`, best
    /// before it `best`, initial `first`), and whether the loop stops.
    pub(crate) fn judge(
        &self,
        error: f64,
        previous: f64,
        best: f64,
        first: f64,
        (strikes, above): (usize, usize),
    ) -> (usize, usize, bool) {
        let worse_than_start = error > Self::START_MARGIN * first;
        let strikes = if (error > self.growth * best || worse_than_start) && error > previous {
            strikes + 1
        } else {
            0
        };
        let above = if error > self.growth * best {
            above + 1
        } else {
            0
        };
        let stop = strikes >= self.patience
            || (strikes >= 2.min(self.patience) && worse_than_start)
            || above >= self.window;
        (strikes, above, stop)
    }
}

impl Default for Divergence {
    fn default() -> Self {
        Self {
            growth: Self::DEFAULT_GROWTH,
            patience: Self::DEFAULT_PATIENCE,
            window: Self::DEFAULT_WINDOW,
        }
    }
}

/// What the guard did to one experiment's input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clipped {
    /// The experiment whose input was changed.
    pub experiment: Experiment,
    /// Components the law asked beyond `input_limit` (clipped to it).
    pub beyond_limit: usize,
    /// Components whose change from the last trial's input exceeded `max_input_change`.
    pub beyond_change: usize,
    /// The largest |u| the law asked for.
    #[serde(deserialize_with = "float_or_nan")]
    pub max_requested: f64,
}

/// A number that JSON may hold as `null` (a non-finite value), read back as NaN.
fn float_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// What [`Guard::apply`] did, before it is tied to an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Clip {
    /// Components clipped to the limit.
    pub beyond_limit: usize,
    /// Components held to the change limit.
    pub beyond_change: usize,
    /// The largest |u| asked for.
    pub max_requested: f64,
}

impl Clip {
    /// Whether the input was changed.
    pub fn changed(&self) -> bool {
        self.beyond_limit + self.beyond_change > 0
    }
}

fn per_channel(v: &[f64], i: usize) -> f64 {
    v[i % v.len()]
}

impl Guard {
    /// The guards a machine gets by default: its actuator limit (if it has one) and the
    /// divergence rule with its defaults; no limit on the change between trials.
    pub fn machine(input_limit: Option<Vec<f64>>) -> Self {
        Self {
            input_limit,
            max_input_change: None,
            divergence: Some(Divergence::default()),
        }
    }

    /// Whether it guards anything.
    pub fn is_active(&self) -> bool {
        self.input_limit.is_some() || self.max_input_change.is_some() || self.divergence.is_some()
    }

    /// Checks the settings: limits finite and > 0, one or `channels` of them, `growth` > 1,
    /// `patience` ≥ 1.
    ///
    /// # Errors
    /// [`LawError::InvalidEntry`], [`LawError::InvalidParameter`] or [`LawError::Length`].
    pub fn validate(&self, channels: usize) -> Result<(), LawError> {
        for (what, v) in [
            ("input_limit", &self.input_limit),
            ("max_input_change", &self.max_input_change),
        ] {
            let Some(v) = v else { continue };
            if v.len() != 1 && v.len() != channels {
                return Err(LawError::Length {
                    what,
                    found: v.len(),
                    expected: channels,
                });
            }
            if let Some((index, &value)) = v
                .iter()
                .enumerate()
                .find(|(_, x)| !(x.is_finite() && **x > 0.0))
            {
                return Err(LawError::InvalidEntry {
                    what,
                    index,
                    expected: "a finite number > 0",
                    value,
                });
            }
        }
        if let Some(d) = &self.divergence {
            if !(d.growth.is_finite() && d.growth > 1.0) {
                return Err(LawError::InvalidParameter {
                    what: "divergence growth",
                    expected: "a finite number > 1",
                    value: d.growth,
                });
            }
            if d.patience == 0 || d.window == 0 {
                return Err(LawError::InvalidParameter {
                    what: if d.patience == 0 {
                        "divergence patience"
                    } else {
                        "divergence window"
                    },
                    expected: "≥ 1",
                    value: 0.0,
                });
            }
        }
        Ok(())
    }

    /// Refuses an initial input beyond `input_limit`, naming the first samples, and (when the
    /// guard is active) one with a non-finite component.
    ///
    /// # Errors
    /// [`LawError::OutsideBounds`].
    pub fn check_initial(&self, u0: &[f64], channels: usize) -> Result<(), LawError> {
        if self.is_active() {
            if let Some(i) = u0.iter().position(|x| !x.is_finite()) {
                return Err(LawError::OutsideBounds {
                    bound: "the machine guard's finite-input rule",
                    samples: format!("component {i} (u = {})", u0[i]),
                });
            }
        }
        let Some(limit) = &self.input_limit else {
            return Ok(());
        };
        let beyond: Vec<usize> = (0..u0.len())
            .filter(|&i| u0[i].is_nan() || u0[i].abs() > per_channel(limit, i))
            .collect();
        if beyond.is_empty() {
            return Ok(());
        }
        let m = channels.max(1);
        let mut samples: Vec<String> = beyond
            .iter()
            .take(5)
            .map(|&i| format!("sample {} channel {} (u = {})", i / m, i % m, u0[i]))
            .collect();
        if beyond.len() > 5 {
            samples.push(format!("and {} more", beyond.len() - 5));
        }
        Err(LawError::OutsideBounds {
            bound: "the machine's input_limit",
            samples: format!("{} (limit {limit:?})", samples.join(", ")),
        })
    }

    /// Makes `u` fit the guards: each component first within ±`max_input_change` of
    /// `previous` (the last trial's input, when there is one), then within ±`input_limit`.
    /// A non-finite component becomes the previous input's (0 without one) and counts as
    /// beyond the limit.
    pub fn apply(&self, previous: Option<&[f64]>, u: &mut [f64]) -> Clip {
        let mut clip = Clip::default();
        for (i, x) in u.iter_mut().enumerate() {
            let before = previous.map_or(0.0, |p| p[i]);
            clip.max_requested = clip.max_requested.max(x.abs());
            if !x.is_finite() {
                clip.max_requested = f64::INFINITY;
                *x = before;
                clip.beyond_limit += 1;
                continue;
            }
            if let (Some(d), Some(p)) = (&self.max_input_change, previous) {
                let d = per_channel(d, i);
                let lo = p[i] - d;
                let hi = p[i] + d;
                if *x < lo || *x > hi {
                    *x = x.clamp(lo, hi);
                    clip.beyond_change += 1;
                }
            }
            if let Some(l) = &self.input_limit {
                let l = per_channel(l, i);
                if x.abs() > l {
                    *x = x.clamp(-l, l);
                    clip.beyond_limit += 1;
                }
            }
        }
        clip
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs the rule over a recorded ‖e_k‖₂ trace; the iteration where it stops.
    fn stops_at(d: &Divergence, e: &[f64]) -> Option<usize> {
        let (mut counts, mut best) = ((0, 0), e[0]);
        for k in 1..e.len() {
            let (s, a, stop) = d.judge(e[k], e[k - 1], best, e[0], counts);
            if stop {
                return Some(k);
            }
            counts = (s, a);
            best = best.min(e[k]);
        }
        None
    }

    #[test]
    fn the_rule_stops_growth_and_a_law_stuck_far_from_its_best() {
        let d = Divergence::default();
        // ILC-QP on robot-lag (real-machines.md §1): two strikes past 1.1 ‖e₀‖ at k = 4.
        let qp = [10.982385, 6.032246, 3.890902, 73.27883, 1774.029, 34047.76];
        assert_eq!(stops_at(&d, &qp), Some(4));
        // The D² law on the MuJoCo robot (recorded, unguarded): best 0.70 at k = 5, then it
        // swings between 5 and 16 without growing three times in a row: the window stops it
        // twenty trials after its best.
        let mut d2 = vec![
            15.0534, 9.1312, 5.202, 2.7932, 1.4285, 0.7024, 5.031, 15.7574, 8.5155, 8.1331,
            16.3145, 11.9701, 5.5027, 13.1333, 14.6707, 6.9695, 9.3181, 16.2544, 9.2667,
        ];
        let tail: Vec<f64> = d2[6..].to_vec();
        d2.extend(tail);
        assert_eq!(stops_at(&d, &d2), Some(25));
        // A spike of fourteen trials above twice the best, then a new best: not stopped.
        let mut spike = vec![4.6, 1.0];
        spike.extend((0..14).map(|i| 2.5 + 0.1 * f64::from(i % 2)));
        spike.extend([0.9, 0.8]);
        assert_eq!(stops_at(&d, &spike), None);
        // Just above ‖e₀‖ is not "worse than the start" (the 10 % margin).
        let flat = [1.0, 1.02, 1.04, 1.06, 1.08, 1.09];
        assert_eq!(stops_at(&d, &flat), None);
    }
}
