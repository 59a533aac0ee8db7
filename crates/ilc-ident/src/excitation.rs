//! Identification trials: u₀ plus an excitation that makes every Markov block observable,
//! kept within the machine's input limit.
use crate::IdentError;
use serde::{Deserialize, Serialize};

/// The signal added to u₀.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Excitation {
    /// ±a on one input channel at step 0 per trial: the differences are a·δ, so the blocks'
    /// columns come out without any inversion (best conditioned; least energy, so the
    /// weakest under noise).
    Impulse,
    /// A pseudo-random binary signal ±a on every channel, a new level drawn every `hold`
    /// steps (seeded xorshift: reproducible), independent per trial and channel.
    Prbs {
        /// Steps each level is held (≥ 1).
        hold: usize,
        /// Seed.
        seed: u64,
    },
}

/// The inputs of `trials` identification trials (each u₀ plus an excitation with
/// amplitude `amplitude` per channel), all within ±`limit` where a limit is given: the
/// amplitude is reduced to the room u₀ leaves, and refused when it leaves none.
///
/// ```
/// use ilc_ident::excitation::{trials, Excitation};
/// let u0 = vec![0.0; 10];
/// let us = trials(&u0, 1, Excitation::Prbs { hold: 2, seed: 7 }, 3, &[0.5], Some(&[1.0]))?;
/// assert_eq!(us.len(), 3);
/// assert!(us.iter().flatten().all(|x| x.abs() <= 0.5));
/// # Ok::<(), ilc_ident::IdentError>(())
/// ```
///
/// # Errors
/// [`IdentError::Setting`] for an amplitude ≤ 0, a hold of 0, a u₀ that already uses the
/// whole limit on a channel, or lists of the wrong length.
pub fn trials(
    u0: &[f64],
    m: usize,
    excitation: Excitation,
    count: usize,
    amplitude: &[f64],
    limit: Option<&[f64]>,
) -> Result<Vec<Vec<f64>>, IdentError> {
    let per = |v: &[f64], j: usize| if v.len() == 1 { v[0] } else { v[j] };
    if m == 0 || u0.len() % m != 0 {
        return Err(IdentError::Setting {
            what: "u0",
            expected: format!("N·m values with m = {m}, got {}", u0.len()),
        });
    }
    if amplitude.len() != 1 && amplitude.len() != m {
        return Err(IdentError::Setting {
            what: "amplitude",
            expected: format!(
                "one number or one per input channel ({m}), got {}",
                amplitude.len()
            ),
        });
    }
    let n = u0.len() / m;
    let mut amp = Vec::with_capacity(m);
    for j in 0..m {
        let a = per(amplitude, j);
        if !(a > 0.0 && a.is_finite()) {
            return Err(IdentError::Setting {
                what: "amplitude",
                expected: format!("a finite number > 0 on channel {}, got {a}", j + 1),
            });
        }
        let a = match limit {
            Some(lim) => {
                let peak = (0..n).map(|i| u0[i * m + j].abs()).fold(0.0, f64::max);
                let room = per(lim, j) - peak;
                if room <= 0.0 {
                    return Err(IdentError::Setting {
                        what: "amplitude",
                        expected: format!(
                            "room within the input limit: u₀ already reaches {peak} on channel {} (limit {}), so no excitation fits",
                            j + 1,
                            per(lim, j)
                        ),
                    });
                }
                a.min(room)
            }
            None => a,
        };
        amp.push(a);
    }
    if let Excitation::Prbs { hold: 0, .. } = excitation {
        return Err(IdentError::Setting {
            what: "hold",
            expected: "at least 1 step, got 0".into(),
        });
    }
    let mut out = Vec::with_capacity(count);
    for t in 0..count {
        let mut u = u0.to_vec();
        match excitation {
            Excitation::Impulse => {
                let j = t % m;
                let sign = if (t / m) % 2 == 0 { 1.0 } else { -1.0 };
                u[j] += sign * amp[j];
            }
            Excitation::Prbs { hold, seed } => {
                let mut state =
                    seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(t as u64 + 1)) | 1;
                let mut level = vec![0.0; m];
                for i in 0..n {
                    if i % hold == 0 {
                        for l in level.iter_mut().take(m) {
                            state ^= state << 13;
                            state ^= state >> 7;
                            state ^= state << 17;
                            *l = if state >> 63 == 0 { 1.0 } else { -1.0 };
                        }
                    }
                    for j in 0..m {
                        u[i * m + j] += level[j] * amp[j];
                    }
                }
            }
        }
        out.push(u);
    }
    Ok(out)
}
