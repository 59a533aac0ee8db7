//! Every law's parameters are range-checked in one place ([`Checked`]), named by their TOML
//! keys, and a law's design refuses what its check refuses.
mod common;
use common::seed;
use ilc_laws::nonlinear::NewtonParams;
use ilc_laws::{
    Checked, ConstrainedParams, Design, FilterParams, GradientParams, InverseParams, LawError,
    LearningFunction, LqrParams, NominalGradientParams, NormOptimalParams, PreviousInput, QFilter,
    StepRule,
};

/// The key a refusal names (with the entry for per-channel keys).
fn key(e: &LawError) -> String {
    match e {
        LawError::InvalidParameter { what, .. } => (*what).to_string(),
        LawError::InvalidEntry { what, index, .. } => format!("{what}[{index}]"),
        other => panic!("not a parameter error: {other}"),
    }
}

fn refused(p: &dyn Checked) -> String {
    key(&p.check().expect_err("must be refused"))
}

#[test]
fn every_default_passes_its_own_check() {
    let all: [&dyn Checked; 8] = [
        &InverseParams::default(),
        &NormOptimalParams::default(),
        &LqrParams::default(),
        &GradientParams::default(),
        &NominalGradientParams { alpha: 0.5 },
        &FilterParams::default(),
        &ConstrainedParams::default(),
        &NewtonParams::default(),
    ];
    for p in all {
        p.check().unwrap();
    }
}

#[test]
fn each_bad_value_is_named_by_its_key() {
    let inv = InverseParams {
        gain: -1.0,
        ..InverseParams::default()
    };
    assert_eq!(refused(&inv), "gain");
    assert_eq!(
        inv.check().unwrap_err().to_string(),
        "gain must be > 0, got -1"
    );
    let inf = InverseParams {
        gain: f64::INFINITY,
        ..InverseParams::default()
    };
    assert_eq!(
        inf.check().unwrap_err().to_string(),
        "gain must be a finite number > 0, got inf"
    );
    let no = |effort| NormOptimalParams {
        effort,
        ..NormOptimalParams::default()
    };
    assert_eq!(refused(&no(-1.0)), "effort");
    assert_eq!(refused(&no(f64::NAN)), "effort");
    let no_r = NormOptimalParams {
        r: 0.0,
        ..NormOptimalParams::default()
    };
    assert_eq!(refused(&no_r), "r");
    let lqr = LqrParams {
        q: f64::NAN,
        ..LqrParams::default()
    };
    assert_eq!(refused(&lqr), "q");
    let fixed = GradientParams {
        step: StepRule::Fixed { alpha: 0.0 },
    };
    assert_eq!(refused(&fixed), "alpha");
    let bb = GradientParams {
        step: StepRule::Safeguarded { fallback: -0.1 },
    };
    assert_eq!(refused(&bb), "fallback_step");
    assert_eq!(refused(&NominalGradientParams { alpha: -2.0 }), "alpha");
    let pd = FilterParams {
        learning: LearningFunction::Pd {
            kp: 0.5,
            kd: f64::NAN,
        },
        q_filter: QFilter::Identity,
    };
    assert_eq!(refused(&pd), "kd");
    let taps = FilterParams {
        learning: LearningFunction::Taps {
            taps: vec![1.0, f64::INFINITY],
            start: 0,
        },
        q_filter: QFilter::Identity,
    };
    assert_eq!(refused(&taps), "taps[1]");
    let bw = FilterParams {
        q_filter: QFilter::Butterworth {
            order: 9,
            cutoff_hz: 2.0,
        },
        ..FilterParams::default()
    };
    assert_eq!(refused(&bw), "order");
    let con = |f: fn(&mut ConstrainedParams)| {
        let mut p = ConstrainedParams {
            u_max: vec![2.0, 2.0],
            ..ConstrainedParams::default()
        };
        f(&mut p);
        refused(&p)
    };
    assert_eq!(con(|p| p.alpha = 2.5), "alpha");
    assert_eq!(con(|p| p.u_max = vec![2.0, -1.0]), "u_max[1]");
    assert_eq!(con(|p| p.du_max = Some(vec![f64::INFINITY])), "du_max[0]");
    assert_eq!(
        con(|p| p.previous_input = PreviousInput::Value(vec![0.0, 3.0])),
        "previous_input[1]"
    );
    assert_eq!(
        refused(&NewtonParams {
            gain: 0.0,
            ..NewtonParams::default()
        }),
        "gain"
    );
}

#[test]
fn a_design_refuses_what_the_check_refuses() {
    let s = seed();
    let bad = InverseParams {
        gain: -1.0,
        ..InverseParams::default()
    };
    let e = bad.design(&s.nominal).map(drop).unwrap_err();
    assert_eq!(key(&e), "gain");
    let bad = FilterParams {
        learning: LearningFunction::D2 { gamma: 0.0 },
        q_filter: QFilter::Identity,
    };
    assert_eq!(key(&bad.design(&s.nominal).map(drop).unwrap_err()), "gamma");
    let bad = NormOptimalParams {
        q: -1.0,
        ..NormOptimalParams::default()
    };
    assert_eq!(key(&bad.design(&s.nominal).map(drop).unwrap_err()), "q");
}
