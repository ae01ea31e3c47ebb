//! The CLI layer: one file per command group. Each parses its arguments, calls the library,
//! prints. Shared helpers: [`Summary`] (one-line summary + `--json FILE`) and [`progress`].

/// `println!` that survives a closed stdout: see [`say`].
macro_rules! sayln {
    ($($t:tt)*) => {
        $crate::cli::say(format!($($t)*))
    };
}

pub mod bench;
pub mod cml;
pub mod demo;
pub mod info;
pub mod matrix;
pub mod mcap;
pub mod segment;
pub mod sim;
pub mod sonar;
pub mod stereo;
pub mod vista;

use std::path::Path;

#[allow(dead_code)] // used by the run/eval commands as they land
/// A run/eval summary: printed as one line `name: k=v k=v …` and optionally written as a
/// JSON object `{"command": name, k: v, …}` (keys documented in README.md).
#[derive(Debug, Clone)]
pub struct Summary {
    name: String,
    fields: Vec<(String, serde_json::Value)>,
}

#[allow(dead_code)]
impl Summary {
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_string(),
            fields: Vec::new(),
        }
    }

    /// Adds a field (any serialisable value; floats print with 4 significant decimals).
    pub fn field(mut self, key: &str, v: impl serde::Serialize) -> Self {
        let v = serde_json::to_value(v).unwrap_or(serde_json::Value::Null);
        self.fields.push((key.to_string(), v));
        self
    }

    /// Adds a field in place.
    pub fn push(&mut self, key: &str, v: impl serde::Serialize) {
        let v = serde_json::to_value(v).unwrap_or(serde_json::Value::Null);
        self.fields.push((key.to_string(), v));
    }

    /// The one-line form.
    pub fn line(&self) -> String {
        let mut s = format!("{}:", self.name);
        for (k, v) in &self.fields {
            let vs = match v {
                serde_json::Value::Number(n) if n.is_f64() => {
                    let f = n.as_f64().unwrap_or(f64::NAN);
                    if f.abs() >= 1000.0 || f == f.trunc() {
                        format!("{f:.1}")
                    } else {
                        format!("{f:.4}")
                    }
                }
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            s.push_str(&format!(" {k}={vs}"));
        }
        s
    }

    /// The JSON form.
    pub fn json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        m.insert("command".into(), self.name.clone().into());
        for (k, v) in &self.fields {
            m.insert(k.clone(), v.clone());
        }
        serde_json::Value::Object(m)
    }

    /// Writes the JSON file when asked (atomically, first: a closed stdout cannot lose it),
    /// then prints the line.
    pub fn emit(&self, json_path: Option<&Path>) -> anyhow::Result<()> {
        if let Some(p) = json_path {
            let text = serde_json::to_string_pretty(&self.json())?;
            vigil::output::write_bytes(p, (text + "\n").as_bytes())?;
        }
        say(self.line());
        Ok(())
    }
}

#[allow(dead_code)]
/// A progress bar over `n` items on stderr, hidden for fewer than 4 items or when stderr is
/// not a terminal and `VIGIL_PROGRESS` is unset.
pub fn progress(n: u64, what: &str) -> indicatif::ProgressBar {
    let show = n >= 4;
    let pb = if show {
        indicatif::ProgressBar::new(n)
    } else {
        indicatif::ProgressBar::hidden()
    };
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_message(what.to_string());
    pb
}

/// Opens the execution backend and says on stderr when it fell back to the CPU (once per
/// process, however many steps open it).
pub fn open_exec() -> anyhow::Result<vigil::gpu::Exec> {
    if let Some(e) = HOST.with(|h| h.borrow().as_ref().map(|h| h.exec.clone())) {
        return Ok(e);
    }
    static SAID: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    let (exec, why) = vigil::gpu::Exec::auto()?;
    if let Some(why) = why {
        if !SAID.swap(true, std::sync::atomic::Ordering::Relaxed) {
            eprintln!("vigil: running the CPU reference kernels ({why})");
        }
    }
    Ok(exec)
}

/// Prints one line on stdout. A closed stdout (`vigil … | head`) is not an error: the rest
/// of the line(s) is dropped silently and the command goes on writing its files (where
/// `println!` would panic with exit 101).
pub fn say(line: impl std::fmt::Display) {
    use std::io::Write;
    if HOST.with(|h| h.borrow().is_some()) {
        return;
    }
    static CLOSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if CLOSED.load(std::sync::atomic::Ordering::Relaxed) {
        return;
    }
    let mut out = std::io::stdout().lock();
    if let Err(e) = writeln!(out, "{line}").and_then(|_| out.flush()) {
        CLOSED.store(true, std::sync::atomic::Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("vigil: warning: cannot write to stdout: {e}");
        }
    }
}

/// A host embedding these commands (the Python module, `src/python.rs`): its execution
/// backend is used instead of opening one, and nothing is printed on stdout (the summary
/// comes back through `--json`). The `vigil` binary never sets it.
#[allow(dead_code)]
pub struct Host {
    pub exec: vigil::gpu::Exec,
}

thread_local! {
    static HOST: std::cell::RefCell<Option<Host>> = const { std::cell::RefCell::new(None) };
}

/// Runs `f` with `host` installed on this thread (removed afterwards, also on error).
#[allow(dead_code)]
pub fn with_host<T>(host: Host, f: impl FnOnce() -> T) -> T {
    struct Reset;
    impl Drop for Reset {
        fn drop(&mut self) {
            HOST.with(|h| h.borrow_mut().take());
        }
    }
    HOST.with(|h| *h.borrow_mut() = Some(host));
    let _reset = Reset;
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_line_and_json() {
        let s = Summary::new("x run")
            .field("frames", 3)
            .field("ms", 1.23456)
            .field("name", "a");
        assert_eq!(s.line(), "x run: frames=3 ms=1.2346 name=a");
        assert_eq!(s.json()["frames"], 3);
        assert_eq!(s.json()["command"], "x run");
    }
}
