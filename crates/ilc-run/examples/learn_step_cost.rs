//! What one `ilc learn step` costs as a run goes on: the seed's ILC-LQR run (configs/seed.toml)
//! learned through a folder, its machine played by the config's simulated actual plant, each
//! step timed (library call, no figure), and the medians around trial 1 and trial 100
//! printed. A step reads one measurement and does one update, so the two should be alike
//! (before `loop.json`, a step replayed every recorded trial: O(k) updates at trial k).
//!
//! `cargo run --release -p ilc-run --example learn_step_cost [CONFIG] [RUN]`
use std::path::Path;
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let config = args.get(1).map_or("configs/seed.toml", String::as_str);
    let run = args.get(2).map_or("ilc-lqr", String::as_str);
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("lab");
    ilc_run::learn::init(Path::new(config), run, &dir, false)?;
    let loaded = ilc_run::schema::load(Path::new(config))?;
    let scenario = ilc_run::batch::build_scenario(&loaded)?;
    let mut machine = scenario.actual_plant()?;
    let p = scenario.nominal_model.n_outputs();
    let dt = loaded.config.scenario.dt;
    let mut seconds = Vec::new();
    let mut y = vec![0.0; machine.n_outputs()];
    let mut state = ilc_run::learn::status(&dir)?;
    while let (Some(next), Some(u)) = (state.next.clone(), state.next_u.clone()) {
        machine.run(&u, &mut y)?;
        let mut text = format!(
            "t{}\n",
            (1..=p).map(|j| format!(",y{j}")).collect::<String>()
        );
        for (i, row) in y.chunks(p).enumerate() {
            text.push_str(&format!("{:?}", (i + 1) as f64 * dt));
            row.iter().for_each(|v| text.push_str(&format!(",{v:?}")));
            text.push('\n');
        }
        std::fs::write(dir.join(&next.output), text)?;
        let started = Instant::now();
        state = ilc_run::learn::step(&dir, false)?;
        seconds.push(started.elapsed().as_secs_f64());
    }
    let median = |from: usize| {
        let mut w: Vec<f64> = seconds.iter().skip(from).take(5).copied().collect();
        w.sort_by(f64::total_cmp);
        w.get(w.len() / 2).copied().unwrap_or(f64::NAN)
    };
    println!(
        "{config} / {run}: {} steps ({}), one step: {:.2} ms at trials 1-5, {:.2} ms at trials 96-100 (median of 5)",
        seconds.len(),
        state.status(),
        median(0) * 1e3,
        median(95) * 1e3
    );
    Ok(())
}
