//! The names of a folder's experiments: trial k is `u_k.csv` → `y_k.csv`, extra experiment j
//! of update k (a law's probe) is `probe_k[_j].csv` → `y_probe_k[_j].csv`, identification
//! trial j (`[identification]`, before the law is designed) is `ident_j.csv` → `y_ident_j.csv`.
use ilc_laws::Experiment;

/// What an experiment is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Label {
    /// Trial k of the loop (input `u_k`, output `y_k`).
    Trial(usize),
    /// Extra experiment j of update k (input `probe_k[_j]`, output `y_probe_k[_j]`).
    Probe(usize, usize),
    /// Identification trial j ≥ 1 (input `ident_j`, output `y_ident_j`; trial 0 is `u_000`).
    Ident(usize),
}

impl Label {
    /// The input file's stem, e.g. `u_003` or `probe_003` (`probe_003_1` for a second one).
    pub fn input_stem(self) -> String {
        match self {
            Label::Trial(k) => format!("u_{k:03}"),
            Label::Probe(k, 0) => format!("probe_{k:03}"),
            Label::Probe(k, j) => format!("probe_{k:03}_{j}"),
            Label::Ident(j) => format!("ident_{j:03}"),
        }
    }
    /// The output file's stem, e.g. `y_003` or `y_probe_003`.
    pub fn output_stem(self) -> String {
        format!("y_{}", self.input_stem().trim_start_matches("u_"))
    }
    /// The label of an experiment the trial loop asks for.
    pub fn of(experiment: Experiment) -> Self {
        match experiment {
            Experiment::Trial(k) => Label::Trial(k),
            Experiment::Probe { iteration, index } => Label::Probe(iteration, index),
        }
    }
    /// Parses an input stem back.
    pub fn from_input_stem(stem: &str) -> Option<Self> {
        if let Some(k) = stem.strip_prefix("u_") {
            return digits(k).map(Label::Trial);
        }
        if let Some(j) = stem.strip_prefix("ident_") {
            return digits(j).filter(|&j| j > 0).map(Label::Ident);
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
            Label::Ident(1),
        ] {
            assert_eq!(Label::from_input_stem(&l.input_stem()), Some(l));
        }
        assert_eq!(Label::Trial(3).output_stem(), "y_003");
        assert_eq!(Label::Probe(3, 0).output_stem(), "y_probe_003");
        assert_eq!(Label::from_input_stem("u_3"), None);
        assert_eq!(Label::from_input_stem("probe_003_0"), None);
        assert_eq!(Label::from_input_stem("v_003"), None);
        assert_eq!(Label::Ident(2).output_stem(), "y_ident_002");
        assert_eq!(Label::from_input_stem("ident_000"), None);
    }
}
