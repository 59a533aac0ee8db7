//! Every figure of every config in `configs/` is drawn and not empty (issue 33): each run's
//! SVG has drawn lines and its PNG decodes at the SVG's size with ink on it. Runs are
//! capped at 2 iterations (the figures' kinds do not depend on the count).
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// (width, height, share of pixels that are not white) of a PNG.
fn png_ink(path: &Path) -> (u32, u32, f64) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let px = &buf[..info.buffer_size()];
    let channels = info.color_type.samples();
    let ink = px
        .chunks_exact(channels)
        .filter(|p| p.iter().take(3).any(|&v| v < 250))
        .count();
    (
        info.width,
        info.height,
        ink as f64 / (px.len() / channels) as f64,
    )
}

/// The `width="…" height="…"` of an SVG's root element.
fn svg_size(text: &str) -> (u32, u32) {
    let attr = |name: &str| -> u32 {
        let key = format!("{name}=\"");
        let start = text.find(&key).map(|i| i + key.len()).unwrap_or(0);
        text[start..]
            .split('"')
            .next()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (attr("width"), attr("height"))
}

#[test]
fn every_figure_of_every_config_is_drawn() {
    let out = tempfile::tempdir().expect("temp dir");
    let mut configs: Vec<PathBuf> = std::fs::read_dir(root().join("configs"))
        .expect("configs/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    configs.sort();
    assert!(configs.len() >= 20, "{configs:?}");
    let mut figures = 0;
    for config in &configs {
        let stem = config.file_stem().and_then(|s| s.to_str()).unwrap_or("x");
        let dir = out.path().join(stem);
        let status = Command::new(env!("CARGO_BIN_EXE_ilc"))
            .args([
                "run",
                "--quiet",
                "--force",
                "--max-iterations",
                "2",
                "--out",
            ])
            .arg(&dir)
            .arg(config)
            .status()
            .expect("ilc run");
        assert!(status.success(), "{}: {status}", config.display());
        let mut svgs: Vec<PathBuf> = std::fs::read_dir(&dir)
            .expect("results")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "svg"))
            .collect();
        svgs.sort();
        assert!(!svgs.is_empty(), "{}: no figures", config.display());
        for svg in svgs {
            let text = std::fs::read_to_string(&svg).expect("svg");
            assert!(
                text.matches("<polyline").count() + text.matches("<circle").count() >= 1,
                "{}: nothing drawn",
                svg.display()
            );
            let (w, h) = svg_size(&text);
            let (pw, ph, ink) = png_ink(&svg.with_extension("png"));
            assert_eq!((pw, ph), (w, h), "{}", svg.display());
            assert!(
                ink > 0.005,
                "{}: {:.4} of the PNG has ink",
                svg.display(),
                ink
            );
            figures += 1;
        }
    }
    println!("{} configs, {figures} figures", configs.len());
}
