//! Stable encodings the other layers share: the FNV-1a hash (fingerprints, noise streams)
//! and JSON without non-finite numbers (NaN and ±∞ written as `null`, read back as NaN).

/// FNV-1a, 64 bit: a hash that stays the same across Rust releases and platforms (std's
/// `DefaultHasher` may change), for fingerprints and seeds.
pub fn fnv1a64(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// f64 vectors with NaN/∞ as `null` (JSON has no non-finite numbers), read back as NaN; for
/// `#[serde(with = "crate::encoding::nan_vec")]`.
pub mod nan_vec {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes `v`, non-finite entries as `null`.
    ///
    /// # Errors
    /// The serializer's.
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| x.is_finite().then_some(*x)))
    }
    /// Reads a list whose `null`s are NaN.
    ///
    /// # Errors
    /// The deserializer's.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let v: Vec<Option<f64>> = Vec::deserialize(d)?;
        Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    }
}

/// An f64 with NaN/∞ as `null`, read back as NaN; for
/// `#[serde(with = "crate::encoding::nan_f64")]`.
pub mod nan_f64 {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes `v`, `null` when it is not finite.
    ///
    /// # Errors
    /// The serializer's.
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        match v.is_finite() {
            true => s.serialize_some(v),
            false => s.serialize_none(),
        }
    }
    /// Reads a number, `null` as NaN.
    ///
    /// # Errors
    /// The deserializer's.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}
