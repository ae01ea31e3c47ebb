//! Output files, safely: plan every path before computing, write each file atomically.
//!
//! Every command that writes files does two things with this module:
//!
//! 1. **Plan** — before any work, register the inputs it reads and every output it will
//!    write in an [`OutputPlan`]. The plan rejects, with a clear message naming both roles:
//!    * an output path used twice (`--json` naming the PFM, a preview naming `map.json`, …);
//!    * an output that is one of the inputs;
//!    * an output file or output folder equal to, or inside, an input folder (`--out`
//!      pointing at the frame folder would read the overlays back in as frames).
//!
//!    Paths are compared after making them absolute, removing `.`/`..` and resolving the
//!    symbolic links of the part that exists, so `out/../a.pfm` and `./a.pfm` collide.
//! 2. **Write** — through [`write_bytes`], `write_with` or an [`AtomicFile`]: the data goes
//!    to a temporary file in the same folder (`.NAME.vigil-tmp.PID.N`) that is renamed over
//!    `NAME` only once everything was written and flushed. A failed write (disk full, a closed
//!    device, a permission error) removes the temporary file and leaves any earlier `NAME`
//!    untouched: no truncated file is ever left under the final name. Every failure is an
//!    [`OutputError::Write`] reading `cannot write FILE: reason`.
//!
//! ```
//! use vigil::output::{OutputPlan, write_bytes};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = std::env::temp_dir().join(format!("vigil-doc-output-{}", std::process::id()));
//! let mut plan = OutputPlan::new();
//! plan.input_dir(&dir.join("frames"), "input frames");
//! let out = plan.dir(&dir.join("out"), "--out")?;
//! let csv = plan.file(&out.join("blobs.csv"), "blob CSV")?;
//! assert!(plan.file(&out.join("./blobs.csv"), "--json").is_err()); // same file twice
//! assert!(plan.dir(&dir.join("frames"), "--out").is_err()); // the input folder
//! plan.create_dirs()?;
//! write_bytes(&csv, b"id,x,y\n")?;
//! assert_eq!(std::fs::read(&csv)?, b"id,x,y\n");
//! # std::fs::remove_dir_all(&dir)?; Ok(()) }
//! ```

use std::ffi::OsString;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Errors planning or writing output files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// Writing, renaming or creating `path` failed.
    #[error("cannot write {}: {reason}", path.display())]
    Write {
        /// The path.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// Two roles name the same path.
    #[error("{} is used both as {first} and as {second}; give each output its own path", path.display())]
    Collision {
        /// The path.
        path: PathBuf,
        /// The first role.
        first: String,
        /// The second role.
        second: String,
    },
    /// An output (file or folder) would land on or inside an input.
    #[error("{} ({what}) would overwrite or land inside the input {} ({input_what}); choose another output path", path.display(), input.display())]
    OverInput {
        /// The output.
        path: PathBuf,
        /// Its role.
        what: String,
        /// The input.
        input: PathBuf,
        /// The input's role.
        input_what: String,
    },
}

impl OutputError {
    /// The reason alone (without the path), for callers that name the path themselves.
    pub fn reason(&self) -> String {
        match self {
            OutputError::Write { reason, .. } => reason.clone(),
            other => other.to_string(),
        }
    }

    fn write(path: &Path, reason: impl std::fmt::Display) -> Self {
        OutputError::Write {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}

#[derive(Debug, Clone)]
struct Entry {
    given: PathBuf,
    key: PathBuf,
    what: String,
    dir: bool,
}

/// Every input and output path of one command, checked as they are added.
#[derive(Debug, Clone, Default)]
pub struct OutputPlan {
    inputs: Vec<Entry>,
    outputs: Vec<Entry>,
}

impl OutputPlan {
    /// An empty plan.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers an input file (`what` names it in messages, e.g. `"--left"`).
    pub fn input_file(&mut self, path: &Path, what: &str) -> &mut Self {
        self.inputs.push(entry(path, what, false));
        self
    }

    /// Registers an input folder: no output may be it or lie inside it.
    pub fn input_dir(&mut self, path: &Path, what: &str) -> &mut Self {
        self.inputs.push(entry(path, what, true));
        self
    }

    /// Registers an output file; returns the path as given for convenience.
    pub fn file(&mut self, path: &Path, what: &str) -> Result<PathBuf, OutputError> {
        self.add(entry(path, what, false))
    }

    /// Registers an output file `dir/name` (the usual case under `--out DIR`).
    pub fn file_in(&mut self, dir: &Path, name: &str, what: &str) -> Result<PathBuf, OutputError> {
        self.file(&dir.join(name), what)
    }

    /// Registers an output folder (created by [`OutputPlan::create_dirs`]).
    pub fn dir(&mut self, path: &Path, what: &str) -> Result<PathBuf, OutputError> {
        self.add(entry(path, what, true))
    }

    /// The registered output files, in order.
    pub fn files(&self) -> impl Iterator<Item = &Path> {
        self.outputs
            .iter()
            .filter(|e| !e.dir)
            .map(|e| e.given.as_path())
    }

    /// Creates every registered output folder and the parent folder of every output file.
    pub fn create_dirs(&self) -> Result<(), OutputError> {
        for e in &self.outputs {
            let d = if e.dir {
                Some(e.given.as_path())
            } else {
                e.given.parent().filter(|p| !p.as_os_str().is_empty())
            };
            if let Some(d) = d {
                std::fs::create_dir_all(d).map_err(|err| OutputError::write(d, err))?;
            }
        }
        Ok(())
    }

    fn add(&mut self, e: Entry) -> Result<PathBuf, OutputError> {
        for i in &self.inputs {
            let hit = if i.dir {
                e.key.starts_with(&i.key)
            } else {
                e.key == i.key
            };
            if hit {
                return Err(OutputError::OverInput {
                    path: e.given.clone(),
                    what: e.what.clone(),
                    input: i.given.clone(),
                    input_what: i.what.clone(),
                });
            }
        }
        for o in &self.outputs {
            // Two folders may coincide (several roles writing into one --out); a file may
            // coincide with nothing, and no output file may be an output folder.
            let clash = e.key == o.key && !(e.dir && o.dir);
            if clash {
                return Err(OutputError::Collision {
                    path: e.given.clone(),
                    first: o.what.clone(),
                    second: e.what.clone(),
                });
            }
        }
        let given = e.given.clone();
        self.outputs.push(e);
        Ok(given)
    }
}

fn entry(path: &Path, what: &str, dir: bool) -> Entry {
    Entry {
        given: path.to_path_buf(),
        key: normalize(path),
        what: what.to_string(),
        dir,
    }
}

/// Absolute, `.`/`..`-free form of `path` with the symbolic links of its existing prefix
/// resolved (the rest may not exist yet).
pub fn normalize(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    };
    let mut lexical = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                lexical.pop();
            }
            other => lexical.push(other.as_os_str()),
        }
    }
    let mut head = lexical.clone();
    let mut tail: Vec<OsString> = Vec::new();
    loop {
        if let Ok(mut c) = head.canonicalize() {
            for t in tail.iter().rev() {
                c.push(t);
            }
            return c;
        }
        match head.file_name() {
            Some(n) => {
                tail.push(n.to_os_string());
                head.pop();
            }
            None => return lexical,
        }
    }
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A file being written under a temporary name next to its final path. [`AtomicFile::commit`]
/// renames it into place; dropping it uncommitted (an error, a panic) removes it.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    w: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Creates the temporary file for `path` (the folder must exist).
    pub fn create(path: &Path) -> Result<Self, OutputError> {
        let name = path
            .file_name()
            .ok_or_else(|| OutputError::write(path, "the path names no file"))?;
        let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let mut tmp_name = OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(".vigil-tmp.{}.{n}", std::process::id()));
        let tmp = path.with_file_name(tmp_name);
        let f = File::create(&tmp).map_err(|e| OutputError::write(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            w: Some(BufWriter::new(f)),
        })
    }

    /// The writer (buffered).
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.w.as_mut().expect("AtomicFile used after commit")
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes, closes and renames the file into place.
    pub fn commit(mut self) -> Result<(), OutputError> {
        let w = self.w.take().expect("AtomicFile committed twice");
        let f = w
            .into_inner()
            .map_err(|e| OutputError::write(&self.path, e.error()))?;
        // No fsync: local file systems (ext4, xfs, tmpfs) report a full disk at write time,
        // which `into_inner` above surfaces; an fsync per frame would cost ~7 ms each.
        drop(f);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| OutputError::write(&self.path, e))?;
        self.tmp = PathBuf::new();
        Ok(())
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        self.w.take();
        if !self.tmp.as_os_str().is_empty() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    write_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically through `f`; an error from `f` leaves no file behind.
pub(crate) fn write_with<F>(path: &Path, f: F) -> Result<(), OutputError>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let mut a = AtomicFile::create(path)?;
    f(a.writer()).map_err(|e| OutputError::write(path, e))?;
    a.commit()
}

// ------------------------------------------------------------------------ CSV tables

/// A float written with exactly `N` decimals (`format!("{:.N}")`), so that a CSV row type
/// derived with serde keeps the fixed-precision columns of the file formats.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Fixed<const N: usize>(pub f64);

impl<const N: usize> serde::Serialize for Fixed<N> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:.*}", N, self.0))
    }
}

/// The CSV writer every table of vigil goes through (`csv` crate: `\n` line ends, fields
/// quoted only where needed).
fn csv_writer() -> csv::Writer<Vec<u8>> {
    csv_writer_quoting(csv::QuoteStyle::Necessary)
}

fn csv_writer_quoting(style: csv::QuoteStyle) -> csv::Writer<Vec<u8>> {
    csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .quote_style(style)
        .from_writer(Vec::new())
}

/// A free-text CSV field that its file format always writes inside double quotes, with
/// every `"` in it turned into `'` (the `detail` column of the MATRIX `events.csv`). Only
/// for tables written with [`csv_text_verbatim`], which leaves the quotes as they are.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Quoted(pub String);

impl serde::Serialize for Quoted {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("\"{}\"", self.0.replace('"', "'")))
    }
}

/// Like `csv_text`, but the writer quotes and escapes nothing: for row types whose fields
/// are numbers, fixed tokens and [`Quoted`] text, so that no field holds a bare separator
/// or quote and the bytes are those of the file format.
pub fn csv_text_verbatim<T: serde::Serialize + Default>(
    rows: impl IntoIterator<Item = T>,
) -> String {
    write_rows(csv_writer_quoting(csv::QuoteStyle::Never), rows)
}

/// The header line (without the line end) of the CSV table of row type `T`: its serde
/// field names in declaration order.
pub(crate) fn csv_header<T: serde::Serialize + Default>() -> String {
    let mut w = csv_writer();
    // A flat row of numbers, strings and options always serializes.
    w.serialize(T::default())
        .expect("a CSV row type is a flat struct (checked by its tests)");
    let b = w.into_inner().unwrap_or_default();
    let text = String::from_utf8_lossy(&b);
    text.lines().next().unwrap_or("").to_string()
}

/// A CSV table: the header from `T`'s field names (also for no rows), then one line per
/// row. `T` is a flat struct (numbers, strings, options, [`Fixed`]); a nested type is a
/// programming error caught by the row type's tests.
pub(crate) fn csv_text<T: serde::Serialize + Default>(rows: impl IntoIterator<Item = T>) -> String {
    write_rows(csv_writer(), rows)
}

/// Serializes `rows` with `w` (the header from `T`'s field names, also for no rows).
fn write_rows<T: serde::Serialize + Default>(
    mut w: csv::Writer<Vec<u8>>,
    rows: impl IntoIterator<Item = T>,
) -> String {
    let mut any = false;
    for r in rows {
        w.serialize(r)
            .expect("a CSV row type is a flat struct (checked by its tests)");
        any = true;
    }
    if !any {
        return csv_header::<T>() + "\n";
    }
    let b = w.into_inner().unwrap_or_default();
    String::from_utf8(b).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Serialize, Default)]
    struct Row {
        frame: usize,
        t: Fixed<3>,
        name: String,
        nees: Option<Fixed<2>>,
    }

    #[derive(serde::Serialize, Default)]
    struct Event {
        t: Fixed<2>,
        latency_ms: Option<Fixed<3>>,
        detail: Quoted,
    }

    #[test]
    fn verbatim_tables_always_quote_free_text_and_nothing_else() {
        let rows = [
            Event {
                t: Fixed(1.0),
                latency_ms: Some(Fixed(2.5)),
                detail: Quoted("a, \"b\"".into()),
            },
            Event::default(),
        ];
        assert_eq!(
            csv_text_verbatim(rows),
            "t,latency_ms,detail\n1.00,2.500,\"a, 'b'\"\n0.00,,\"\"\n"
        );
        assert_eq!(
            csv_text_verbatim(Vec::<Event>::new()),
            "t,latency_ms,detail\n"
        );
    }

    #[test]
    fn csv_tables_keep_fixed_precision_and_quote_only_where_needed() {
        let rows = [
            Row {
                frame: 0,
                t: Fixed(0.5),
                name: "a".into(),
                nees: Some(Fixed(1.0 / 3.0)),
            },
            Row {
                frame: 1,
                t: Fixed(-2.0),
                name: "b, \"c\"".into(),
                nees: None,
            },
        ];
        assert_eq!(
            csv_text(rows),
            "frame,t,name,nees\n0,0.500,a,0.33\n1,-2.000,\"b, \"\"c\"\"\",\n"
        );
        assert_eq!(csv_text(Vec::<Row>::new()), "frame,t,name,nees\n");
        assert_eq!(csv_header::<Row>(), "frame,t,name,nees");
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "vigil-output-{tag}-{}-{}",
            std::process::id(),
            TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn leftovers(d: &Path) -> Vec<String> {
        std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect()
    }

    #[test]
    fn same_file_twice_is_a_collision_naming_both_roles() {
        let d = tmpdir("coll");
        let mut p = OutputPlan::new();
        p.file(&d.join("a.pfm"), "--out").unwrap();
        let e = p.file(&d.join("x/../a.pfm"), "--json").unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("--out") && m.contains("--json") && m.contains("a.pfm"),
            "{m}"
        );
        // A different name is fine.
        p.file(&d.join("b.json"), "--json").unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn output_equal_to_input_file_is_rejected() {
        let d = tmpdir("in");
        std::fs::write(d.join("left.png"), b"x").unwrap();
        let mut p = OutputPlan::new();
        p.input_file(&d.join("left.png"), "--left");
        let e = p.file(&d.join("./left.png"), "--preview").unwrap_err();
        assert!(matches!(e, OutputError::OverInput { .. }), "{e}");
        assert!(e.to_string().contains("--left"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn out_folder_equal_to_or_inside_input_folder_is_rejected() {
        let d = tmpdir("indir");
        std::fs::create_dir_all(d.join("frames")).unwrap();
        let mut p = OutputPlan::new();
        p.input_dir(&d.join("frames"), "frame folder");
        assert!(p.dir(&d.join("frames"), "--out").is_err());
        assert!(p.dir(&d.join("frames/./"), "--out").is_err());
        assert!(p.dir(&d.join("frames/sub"), "--out").is_err());
        assert!(p.file(&d.join("frames/blobs.csv"), "--json").is_err());
        // A sibling folder, and the parent folder itself, are fine.
        p.dir(&d.join("out"), "--out").unwrap();
        p.dir(&d, "--figures").unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn symlinked_paths_collide() {
        let d = tmpdir("link");
        std::fs::create_dir_all(d.join("real")).unwrap();
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(d.join("real"), d.join("alias")).unwrap();
            let mut p = OutputPlan::new();
            p.file(&d.join("real/a.csv"), "csv").unwrap();
            assert!(p.file(&d.join("alias/a.csv"), "json").is_err());
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn two_roles_may_share_a_folder_but_a_file_may_not_be_a_folder() {
        let d = tmpdir("dirs");
        let mut p = OutputPlan::new();
        p.dir(&d.join("out"), "--out").unwrap();
        p.dir(&d.join("out"), "--figures").unwrap();
        assert!(p.file(&d.join("out"), "--json").is_err());
        p.file(&d.join("out/s.json"), "--json").unwrap();
        assert_eq!(p.files().count(), 1);
        p.create_dirs().unwrap();
        assert!(d.join("out").is_dir());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn write_replaces_atomically_and_leaves_no_temp() {
        let d = tmpdir("w");
        let f = d.join("a.txt");
        write_bytes(&f, b"one").unwrap();
        write_bytes(&f, b"two").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        assert_eq!(leftovers(&d), vec!["a.txt".to_string()]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn failed_write_keeps_the_old_file_and_removes_the_temp() {
        let d = tmpdir("fail");
        let f = d.join("a.txt");
        write_bytes(&f, b"old").unwrap();
        let e = write_with(&f, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::new(
                std::io::ErrorKind::StorageFull,
                "No space left on device",
            ))
        })
        .unwrap_err();
        let m = e.to_string();
        assert!(m.starts_with("cannot write ") && m.contains("a.txt"), "{m}");
        assert!(m.contains("No space left"), "{m}");
        assert!(!m.contains("cannot read"), "{m}");
        assert_eq!(std::fs::read(&f).unwrap(), b"old");
        assert_eq!(leftovers(&d), vec!["a.txt".to_string()]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn uncommitted_atomic_file_is_removed_on_drop() {
        let d = tmpdir("drop");
        {
            let mut a = AtomicFile::create(&d.join("x.bin")).unwrap();
            a.writer().write_all(b"abc").unwrap();
        }
        assert!(leftovers(&d).is_empty());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn missing_folder_says_cannot_write() {
        let d = tmpdir("nodir");
        let f = d.join("missing/a.txt");
        let m = write_bytes(&f, b"x").unwrap_err().to_string();
        assert!(
            m.starts_with("cannot write ") && m.contains("missing/a.txt"),
            "{m}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
