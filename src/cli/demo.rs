//! `vigil demo [--out DIR]`: every pipeline that exists, on the bundled `assets/`.
//! Each pipeline adds one step here; a failing step is reported and the others still run.

use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Output folder (created).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Folder holding the bundled sample data.
    #[arg(long, default_value = "assets")]
    pub assets: PathBuf,
}

type Step = (&'static str, fn(&Path, &Path) -> anyhow::Result<String>);

/// The demo steps: (name, fn(assets, out) -> one-line result).
fn steps() -> Vec<Step> {
    vec![
        ("sonar front end", super::bench::demo_frontend),
        ("sonar segment", super::sonar::demo),
        ("cml", super::cml::demo),
        ("matrix story", super::matrix::demo),
        ("stereo disparity", super::stereo::demo),
        ("stereo segment", super::segment::demo),
        ("vista", super::vista::demo),
    ]
}

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    let mut plan = vigil::output::OutputPlan::new();
    plan.input_dir(&a.assets, "--assets");
    plan.dir(&a.out, "--out")?;
    plan.create_dirs()?;
    let mut failed = 0;
    for (name, f) in steps() {
        let dir = a.out.join(name.replace(' ', "_"));
        std::fs::create_dir_all(&dir).map_err(|e| vigil::output::OutputError::Write {
            path: dir.clone(),
            reason: e.to_string(),
        })?;
        let t = std::time::Instant::now();
        match f(&a.assets, &dir) {
            Ok(msg) => sayln!("[ok] {name} ({:.2} s): {msg}", t.elapsed().as_secs_f64()),
            Err(e) => {
                failed += 1;
                sayln!("[failed] {name}: {e:#}");
            }
        }
    }
    sayln!("demo outputs in {}", a.out.display());
    if failed > 0 {
        anyhow::bail!("{failed} demo step(s) failed");
    }
    Ok(())
}
