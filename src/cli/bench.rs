//! `vigil bench [--json]`: one table of stage timings on the current adapter.

use std::path::Path;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Print the rows as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Repetitions per stage (median reported).
    #[arg(long, default_value_t = 15)]
    pub reps: usize,
    /// Frame width for image stages.
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    /// Frame height for image stages.
    #[arg(long, default_value_t = 480)]
    pub height: usize,
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let exec = super::open_exec()?;
    let cfg = vigil::bench::BenchConfig {
        reps: a.reps.max(1),
        width: a.width,
        height: a.height,
    };
    vigil::image::check_size("bench frame", cfg.width, cfg.height)?;
    let mpx = (cfg.width * cfg.height) as f64 / 1e6;
    if mpx > 4.0 {
        eprintln!(
            "vigil bench: {}x{} ({mpx:.0} Mpx) frames, {} repetitions per stage: this takes minutes on a CPU device",
            cfg.width, cfg.height, cfg.reps
        );
    }
    let rows = vigil::bench::run_all(&exec, &cfg);
    if a.json {
        let v = serde_json::json!({ "adapter": exec.describe(), "rows": rows });
        super::say(serde_json::to_string_pretty(&v)?);
    } else {
        super::say(format!("adapter: {}", exec.describe()));
        super::say(vigil::bench::table(&rows).trim_end());
    }
    let failed: Vec<&str> = rows
        .iter()
        .filter(|r| r.ms.is_nan())
        .map(|r| r.stage.as_str())
        .collect();
    if !failed.is_empty() {
        anyhow::bail!("{} stage(s) failed: {}", failed.len(), failed.join(", "));
    }
    Ok(())
}

/// Demo step: the front end on the bundled real side-scan crop; writes the median-filtered
/// image and the hysteresis mask.
pub fn demo_frontend(assets: &Path, out: &Path) -> anyhow::Result<String> {
    use vigil::frontend::{FrontEnd, FrontEndParams, Readback};
    let path = assets.join("sonar/pyhum_b002_640x480.png");
    let img = vigil::image::Gray8::load(&path)?;
    let exec = super::open_exec()?;
    let mut fe = FrontEnd::new(&exec);
    let o = fe.run(
        &img,
        &FrontEndParams::default(),
        Readback {
            filtered: true,
            labels: true,
        },
    )?;
    if let Some(f) = &o.filtered {
        f.save(out.join("median.png"))?;
    }
    if let Some(m) = o.mask() {
        m.save(out.join("mask.png"))?;
    }
    Ok(format!(
        "{} components (low={}, high={}) on {} via {}",
        o.components.len(),
        o.low,
        o.high,
        path.display(),
        exec.describe()
    ))
}
