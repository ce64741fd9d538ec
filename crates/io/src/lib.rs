//! Safe outputs, the one place where touchtrack decides how a result reaches the disk.
//!
//! Every command's output is either a single file ([`write_file`], [`write_file_with`]) or a
//! folder ([`OutputDir`]). Both are built under a hidden temporary sibling (the `tempfile`
//! crate) and moved into place by a rename at the very end, so a reader never sees half an
//! output and a failed or killed run leaves any previous output as it was. An existing output
//! is replaced only when the caller passes [`Overwrite::Replace`] (the CLI's `--force`);
//! symbolic links, FIFOs, sockets and devices are never replaced; and
//! [`check_outside_inputs`] refuses an output that is, contains or lies inside one of the
//! command's inputs, since replacing it would delete the input.
//!
//! ```
//! use touchtrack_io::{write_file, Overwrite};
//! let path = std::env::temp_dir().join(format!("touchtrack-io-doc-{}.txt", std::process::id()));
//! write_file(&path, b"first", Overwrite::Refuse)?;
//! // A second write needs permission to replace, and then swaps the file whole.
//! assert!(write_file(&path, b"second", Overwrite::Refuse).is_err());
//! write_file(&path, b"second", Overwrite::Replace)?;
//! assert_eq!(std::fs::read(&path)?, b"second");
//! # std::fs::remove_file(&path)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

use std::io::Write;
use std::path::{Component, Path, PathBuf};

/// An output cannot be written safely.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The output exists and replacing it was not asked for.
    #[error("{} already exists; pass --force to replace it", path.display())]
    Exists {
        /// The existing output.
        path: PathBuf,
    },
    /// The output path names something that is not a regular file or folder.
    #[error(
        "{} is {kind}; refusing to replace it (an output must be a regular file or folder)",
        path.display()
    )]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is ("a symbolic link", "a FIFO, socket or device", "a folder" …).
        kind: &'static str,
    },
    /// The output would overwrite one of the command's inputs.
    #[error(
        "output {} {relation} input {}; choose an output outside the inputs",
        output.display(),
        input.display()
    )]
    OverlapsInput {
        /// The output.
        output: PathBuf,
        /// The input it overlaps.
        input: PathBuf,
        /// "is the same path as", "is inside" or "contains".
        relation: &'static str,
    },
    /// The operating system refused.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What to do when the output already exists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Overwrite {
    /// Fail with [`OutputError::Exists`] (the default).
    #[default]
    Refuse,
    /// Replace it, atomically, once the new output is complete (`--force`).
    Replace,
}

impl Overwrite {
    /// `Replace` when `force` is set.
    pub fn from_force(force: bool) -> Overwrite {
        if force {
            Overwrite::Replace
        } else {
            Overwrite::Refuse
        }
    }
}

/// What an existing output path is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExistingKind {
    /// A regular file.
    File,
    /// A folder.
    Dir,
}

/// Checks that `path` may receive an output: absent, or a regular file or folder that
/// `overwrite` allows replacing. Returns what is there now.
pub fn check_target(
    path: &Path,
    overwrite: Overwrite,
) -> Result<Option<ExistingKind>, OutputError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_error(path)(e)),
    };
    let ft = meta.file_type();
    let kind = if ft.is_symlink() {
        return Err(OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "a symbolic link",
        });
    } else if ft.is_file() {
        ExistingKind::File
    } else if ft.is_dir() {
        ExistingKind::Dir
    } else {
        return Err(OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "a FIFO, socket or device",
        });
    };
    match overwrite {
        Overwrite::Refuse => Err(OutputError::Exists {
            path: path.to_path_buf(),
        }),
        Overwrite::Replace => Ok(Some(kind)),
    }
}

/// `path` made absolute, with its longest existing prefix resolved (links, `..`), so two
/// spellings of one place compare equal even when the tail does not exist yet.
fn resolved(path: &Path) -> Result<PathBuf, OutputError> {
    let abs = std::path::absolute(path).map_err(io_error(path))?;
    let mut tail: Vec<Component> = Vec::new();
    let mut head = abs.as_path();
    loop {
        if let Ok(c) = head.canonicalize() {
            let mut out = c;
            for part in tail.iter().rev() {
                match part {
                    Component::ParentDir => {
                        out.pop();
                    }
                    Component::CurDir => {}
                    other => out.push(other.as_os_str()),
                }
            }
            return Ok(out);
        }
        match (head.parent(), head.components().next_back()) {
            (Some(parent), Some(last)) => {
                tail.push(last);
                head = parent;
            }
            _ => return Ok(abs),
        }
    }
}

/// Refuses an `output` that is, lies inside, or contains one of `inputs` (replacing it
/// would delete the input).
pub fn check_outside_inputs(output: &Path, inputs: &[&Path]) -> Result<(), OutputError> {
    let out = resolved(output)?;
    for input in inputs {
        let inp = resolved(input)?;
        let relation = if out == inp {
            "is the same path as"
        } else if out.starts_with(&inp) {
            "is inside"
        } else if inp.starts_with(&out) {
            "contains"
        } else {
            continue;
        };
        return Err(OutputError::OverlapsInput {
            output: output.to_path_buf(),
            input: input.to_path_buf(),
            relation,
        });
    }
    Ok(())
}

/// The folder holding `path` (`.` for a bare name) and `path`'s last component.
fn parent_and_name(path: &Path) -> Result<(PathBuf, String), OutputError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "not a file or folder name",
        })?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io_error(&parent))?;
    Ok((parent, name))
}

/// A temporary-name builder with a prefix, and the permissions of an ordinary file or folder
/// (0644 / 0755) rather than tempfile's private 0600 / 0700: the output is the user's file,
/// not a secret.
fn builder(prefix: &str, mode: u32) -> tempfile::Builder<'_, 'static> {
    let mut b = tempfile::Builder::new();
    b.prefix(prefix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        b.permissions(std::fs::Permissions::from_mode(mode));
    }
    #[cfg(not(unix))]
    let _ = mode;
    b
}

/// A fresh name beside `target` for moving the old output aside during the swap.
fn aside_name(parent: &Path, name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let mut i = 0u32;
    loop {
        let p = parent.join(format!(".{name}.old-{}-{nanos}-{i}", std::process::id()));
        if std::fs::symlink_metadata(&p).is_err() {
            return p;
        }
        i += 1;
    }
}

/// The process id in an aside name `.NAME.old-PID-NANOS-I`, when `entry` is one for `name`.
fn aside_pid(entry: &str, name: &str) -> Option<u32> {
    let rest = entry.strip_prefix(&format!(".{name}.old-"))?;
    rest.split('-').next()?.parse().ok()
}

/// Whether process `pid` is running (`None`: cannot tell on this system).
fn process_alive(pid: u32) -> Option<bool> {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return None;
    }
    Some(pid == std::process::id() || proc.join(pid.to_string()).exists())
}

/// Finishes a swap that a killed run left half done. The swap renames the old output to
/// `.NAME.old-PID-…`, renames the new one into place, then deletes the old one; a kill
/// between the renames leaves no output and the old one aside. A later run that finds such
/// a folder from a process that no longer runs restores it when the output is missing (the
/// previous output comes back, so `--force` is needed again), and deletes it when the output
/// is in place (it was already replaced). Both are said on stderr. Folders of a running
/// process are left alone: that swap is still in progress.
pub fn recover_interrupted_swap(target: &Path) -> Result<Vec<String>, OutputError> {
    let Some(name) = target.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Ok(Vec::new());
    };
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let Ok(entries) = std::fs::read_dir(&parent) else {
        return Ok(Vec::new());
    };
    let mut stale: Vec<PathBuf> = entries
        .filter_map(|e| e.ok())
        .filter(|e| {
            let entry = e.file_name().to_string_lossy().into_owned();
            aside_pid(&entry, &name).is_some_and(|pid| process_alive(pid) == Some(false))
        })
        .map(|e| e.path())
        .collect();
    stale.sort();
    let mut said = Vec::new();
    for aside in stale {
        let kind = std::fs::symlink_metadata(&aside).map_err(io_error(&aside))?;
        let present = std::fs::symlink_metadata(target).is_ok();
        let note = if present {
            if kind.is_dir() {
                std::fs::remove_dir_all(&aside).map_err(io_error(&aside))?;
            } else {
                std::fs::remove_file(&aside).map_err(io_error(&aside))?;
            }
            format!(
                "removed {}: the previous output, already replaced, left by a killed run",
                aside.display()
            )
        } else {
            std::fs::rename(&aside, target).map_err(io_error(target))?;
            format!(
                "restored {} from {}: a run was killed while replacing it",
                target.display(),
                aside.display()
            )
        };
        eprintln!("note: {note}");
        said.push(note);
    }
    Ok(said)
}

/// Moves `staged` onto `target`, putting an existing `target` aside first and deleting it
/// only once the new one is in place (restoring it if the second rename fails).
fn swap_in(
    staged: &Path,
    target: &Path,
    existing: Option<ExistingKind>,
) -> Result<(), OutputError> {
    let Some(kind) = existing else {
        return std::fs::rename(staged, target).map_err(io_error(target));
    };
    let (parent, name) = parent_and_name(target)?;
    let aside = aside_name(&parent, &name);
    std::fs::rename(target, &aside).map_err(io_error(target))?;
    if let Err(e) = std::fs::rename(staged, target) {
        let _ = std::fs::rename(&aside, target);
        return Err(io_error(target)(e));
    }
    let removed = match kind {
        ExistingKind::Dir => std::fs::remove_dir_all(&aside),
        ExistingKind::File => std::fs::remove_file(&aside),
    };
    removed.map_err(io_error(&aside))
}

/// Writes a whole file atomically: `fill` writes into a temporary sibling, which replaces
/// `path` only when `fill` succeeded (and `overwrite` allows replacing an existing file).
pub fn write_file_with(
    path: &Path,
    overwrite: Overwrite,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    recover_interrupted_swap(path)?;
    write_without_recovery(path, overwrite, fill)
}

/// [`write_file_with`] for formats that go back to patch what they wrote first (a header
/// that points at an index written last): `fill` gets the temporary file itself, seekable.
pub fn write_file_seekable(
    path: &Path,
    overwrite: Overwrite,
    fill: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    recover_interrupted_swap(path)?;
    write_temp_then_rename(path, overwrite, fill)
}

/// Writes `bytes` to `path` inside a folder being built ([`OutputDir::path`]), replacing
/// what is there: no interrupted swap can lie in a fresh staging folder, so its listing is
/// not scanned for one (a dataset writes thousands of files there).
pub fn write_staged(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    write_without_recovery(path, Overwrite::Replace, |w| w.write_all(bytes))
}

fn write_without_recovery(
    path: &Path,
    overwrite: Overwrite,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    write_temp_then_rename(path, overwrite, |file| {
        let mut w = std::io::BufWriter::new(file);
        fill(&mut w)?;
        w.flush()
    })
}

/// `fill` writes a temporary sibling of `path`, renamed over it only when `fill` succeeded
/// and `overwrite` still allows it; the temporary file is deleted otherwise.
fn write_temp_then_rename(
    path: &Path,
    overwrite: Overwrite,
    fill: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    if check_target(path, overwrite)? == Some(ExistingKind::Dir) {
        return Err(OutputError::NotRegular {
            path: path.to_path_buf(),
            kind: "a folder",
        });
    }
    let (parent, name) = parent_and_name(path)?;
    let prefix = format!(".{name}.tmp-");
    let mut tmp = builder(&prefix, 0o644)
        .tempfile_in(&parent)
        .map_err(io_error(&parent))?;
    fill(tmp.as_file_mut()).map_err(io_error(path))?;
    // Re-check just before the rename: something may have appeared at `path` meanwhile.
    check_target(path, overwrite)?;
    tmp.persist(path).map_err(|e| io_error(path)(e.error))?;
    Ok(())
}

/// Writes `bytes` to `path` atomically (see [`write_file_with`]).
pub fn write_file(path: &Path, bytes: &[u8], overwrite: Overwrite) -> Result<(), OutputError> {
    write_file_with(path, overwrite, |w| w.write_all(bytes))
}

/// An output folder under construction: fill [`OutputDir::path`], then [`OutputDir::commit`]
/// swaps it into place. Dropped without a commit, the temporary folder is deleted and the
/// target is untouched.
#[derive(Debug)]
pub struct OutputDir {
    target: PathBuf,
    overwrite: Overwrite,
    staging: tempfile::TempDir,
}

impl OutputDir {
    /// Starts building `target`, failing now (before any work) if it may not be written.
    pub fn create(target: &Path, overwrite: Overwrite) -> Result<OutputDir, OutputError> {
        recover_interrupted_swap(target)?;
        check_target(target, overwrite)?;
        let (parent, name) = parent_and_name(target)?;
        let prefix = format!(".{name}.tmp-");
        let staging = builder(&prefix, 0o755)
            .tempdir_in(&parent)
            .map_err(io_error(&parent))?;
        Ok(OutputDir {
            target: target.to_path_buf(),
            overwrite,
            staging,
        })
    }

    /// The staging folder to write into.
    pub fn path(&self) -> &Path {
        self.staging.path()
    }

    /// Where the folder goes on commit.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Moves the finished folder into place and returns its path.
    pub fn commit(self) -> Result<PathBuf, OutputError> {
        let existing = check_target(&self.target, self.overwrite)?;
        let staged = self.staging.keep();
        if let Err(e) = swap_in(&staged, &self.target, existing) {
            let _ = std::fs::remove_dir_all(&staged);
            return Err(e);
        }
        Ok(self.target)
    }
}

/// `raw` made safe as one file or folder name inside an output: characters other than
/// ASCII letters, digits, `-`, `_`, `.` and `=` become `_`, a leading `.` (which would make
/// `..`, `.` or a hidden name) becomes `_`, and an empty name becomes `_`. The result never
/// leaves the folder it is joined to.
pub fn safe_name(raw: &str) -> String {
    let mut s: String = raw
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '=') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.starts_with('.') {
        s.replace_range(0..1, "_");
    }
    if s.is_empty() {
        s.push('_');
    }
    s
}

/// A relative path made of [`safe_name`] components (split at `/` and `\`), so an input's
/// own sub-path can name its output without escaping `--out` (`a/../b` becomes `a/__/b`).
pub fn safe_relative_path(raw: &str) -> PathBuf {
    raw.split(['/', '\\'])
        .filter(|c| !c.is_empty())
        .map(safe_name)
        .collect::<PathBuf>()
}

/// One distinct name per entry of `raw`, in order: each made safe with [`safe_name`] (or,
/// `as_paths`, [`safe_relative_path`]); a name more than one entry shares becomes
/// `NAME-1`, `NAME-2` … (by position, skipping any name already taken), so two inputs can
/// never write the same output, whatever they are called. Compared case-insensitively, as
/// on macOS and Windows file systems.
pub fn unique_names(raw: &[String], as_paths: bool) -> Vec<String> {
    unique_output_names(raw, as_paths, &[""], &[])
}

/// [`unique_names`] for outputs written as `NAME + suffix` for every one of `suffixes`
/// beside files of the caller's own (`reserved`, e.g. `summary.json`): no output path
/// equals another, a reserved one, or a folder another output needs (`a.json` beside
/// `a.json/b.json`), so no output can replace another.
pub fn unique_output_names(
    raw: &[String],
    as_paths: bool,
    suffixes: &[&str],
    reserved: &[&str],
) -> Vec<String> {
    let base: Vec<String> = raw.iter().map(|r| safe_base(r, as_paths)).collect();
    let key = |s: &str| s.to_lowercase();
    let mut count: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    for b in &base {
        *count.entry(key(b)).or_default() += 1;
    }
    let mut taken = TakenPaths::default();
    for r in reserved {
        taken.files.insert(key(r));
    }
    let mut out: Vec<Option<String>> = vec![None; base.len()];
    // Names only one entry has keep themselves where they fit.
    for (slot, b) in out.iter_mut().zip(&base) {
        if count[&key(b)] == 1 && taken.try_take(b, suffixes) {
            *slot = Some(b.clone());
        }
    }
    for (slot, b) in out.iter_mut().zip(&base) {
        if slot.is_some() {
            continue;
        }
        let mut k = 1usize;
        loop {
            // A folder above the name may be another output's file: then flatten the path.
            let candidate = if k <= 8 {
                format!("{b}-{k}")
            } else {
                format!("{}-{k}", b.replace('/', "_"))
            };
            if taken.try_take(&candidate, suffixes) {
                *slot = Some(candidate);
                break;
            }
            k += 1;
        }
    }
    out.into_iter().flatten().collect()
}

fn safe_base(raw: &str, as_paths: bool) -> String {
    if !as_paths {
        return safe_name(raw);
    }
    let parts: Vec<String> = safe_relative_path(raw)
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.is_empty() {
        "_".into()
    } else {
        parts.join("/")
    }
}

/// Output paths handed out so far (lower case): the files and the folders above them.
#[derive(Default)]
struct TakenPaths {
    files: std::collections::HashSet<String>,
    folders: std::collections::HashSet<String>,
}

impl TakenPaths {
    /// Takes `name + suffix` for every suffix if none clashes with what is taken.
    fn try_take(&mut self, name: &str, suffixes: &[&str]) -> bool {
        let paths: Vec<String> = suffixes
            .iter()
            .map(|s| format!("{name}{s}").to_lowercase())
            .collect();
        let folders_of = |p: &str| -> Vec<String> {
            p.match_indices('/')
                .map(|(i, _)| p[..i].to_string())
                .collect()
        };
        let clash = paths.iter().any(|p| {
            self.files.contains(p)
                || self.folders.contains(p)
                || folders_of(p).iter().any(|f| self.files.contains(f))
        });
        let distinct: std::collections::HashSet<&String> = paths.iter().collect();
        if clash || distinct.len() < paths.len() {
            return false;
        }
        for p in paths {
            self.folders.extend(folders_of(&p));
            self.files.insert(p);
        }
        true
    }
}

/// An input file cannot be read safely.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Not a regular file (a FIFO, device, socket or folder).
    #[error("{}: {kind}, not a regular file", path.display())]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
    },
    /// Larger than the reader accepts.
    #[error("{}: {size} bytes is more than the {limit} this reader accepts", path.display())]
    TooLarge {
        /// The path.
        path: PathBuf,
        /// Its size.
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// The operating system refused.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Checks that `path` is a regular file (following links) of at most `limit` bytes and
/// returns its size: devices such as `/dev/zero` and FIFOs never end, so they are refused
/// before a byte is read.
pub fn check_input_file(path: &Path, limit: u64) -> Result<u64, InputError> {
    let meta = std::fs::metadata(path).map_err(|source| InputError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let ft = meta.file_type();
    if !ft.is_file() {
        return Err(InputError::NotRegular {
            path: path.to_path_buf(),
            kind: if ft.is_dir() {
                "a folder"
            } else {
                "a FIFO, socket or device"
            },
        });
    }
    if meta.len() > limit {
        return Err(InputError::TooLarge {
            path: path.to_path_buf(),
            size: meta.len(),
            limit,
        });
    }
    Ok(meta.len())
}

/// Reads a whole regular file of at most `limit` bytes (see [`check_input_file`]); the read
/// itself stops at `limit + 1` bytes, should the file grow meanwhile.
pub fn read_input_file(path: &Path, limit: u64) -> Result<Vec<u8>, InputError> {
    use std::io::Read;
    let size = check_input_file(path, limit)?;
    let io = |source| InputError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::with_capacity(size.min(limit) as usize);
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|source| InputError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.len() as u64 > limit {
        return Err(InputError::TooLarge {
            path: path.to_path_buf(),
            size: bytes.len() as u64,
            limit,
        });
    }
    Ok(bytes)
}

impl InputError {
    /// As an `std::io::Error` (for readers whose error type wraps one), message kept.
    pub fn into_io(self) -> std::io::Error {
        match self {
            InputError::Io { source, .. } => source,
            other => {
                let text = other.to_string();
                let problem = text
                    .split_once(": ")
                    .map_or(text.clone(), |(_, p)| p.to_string());
                std::io::Error::new(std::io::ErrorKind::InvalidInput, problem)
            }
        }
    }
}

/// [`read_input_file`] as UTF-8 text.
pub fn read_input_text(path: &Path, limit: u64) -> Result<String, InputError> {
    let bytes = read_input_file(path, limit)?;
    String::from_utf8(bytes).map_err(|e| InputError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hidden_entries(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect()
    }

    #[test]
    fn folder_is_refused_then_replaced_with_force() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("keep.txt"), b"old").unwrap();
        let e = OutputDir::create(&target, Overwrite::Refuse).unwrap_err();
        assert!(matches!(e, OutputError::Exists { .. }), "{e}");
        assert!(e.to_string().contains("--force"));
        let out = OutputDir::create(&target, Overwrite::Replace).unwrap();
        std::fs::write(out.path().join("new.txt"), b"new").unwrap();
        assert!(target.join("keep.txt").exists(), "untouched until commit");
        out.commit().unwrap();
        assert!(!target.join("keep.txt").exists());
        assert_eq!(std::fs::read(target.join("new.txt")).unwrap(), b"new");
        assert!(hidden_entries(root.path()).is_empty());
    }

    #[test]
    fn dropped_folder_leaves_nothing() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        {
            let out = OutputDir::create(&target, Overwrite::Refuse).unwrap();
            std::fs::write(out.path().join("x"), b"x").unwrap();
        }
        assert!(!target.exists());
        assert!(hidden_entries(root.path()).is_empty());
    }

    #[test]
    fn failed_file_write_keeps_the_old_file_and_no_temp() {
        let root = tempfile::tempdir().unwrap();
        let path = root.path().join("f.txt");
        std::fs::write(&path, b"old").unwrap();
        let e = write_file_with(&path, Overwrite::Replace, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("boom"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("boom"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert!(hidden_entries(root.path()).is_empty());
        assert!(write_file(&path, b"new", Overwrite::Refuse).is_err());
        write_file(&path, b"new", Overwrite::Replace).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
    }

    #[cfg(unix)]
    #[test]
    fn links_and_fifos_are_never_replaced() {
        let root = tempfile::tempdir().unwrap();
        let real = root.path().join("real");
        std::fs::write(&real, b"data").unwrap();
        let link = root.path().join("link");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        let e = write_file(&link, b"x", Overwrite::Replace).unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        let fifo = root.path().join("fifo");
        let ok = std::process::Command::new("mkfifo").arg(&fifo).status();
        if ok.is_ok_and(|s| s.success()) {
            let e = write_file(&fifo, b"x", Overwrite::Replace).unwrap_err();
            assert!(e.to_string().contains("FIFO"), "{e}");
        }
        assert_eq!(std::fs::read(&real).unwrap(), b"data");
    }

    #[test]
    fn outputs_overlapping_inputs_are_refused() {
        let root = tempfile::tempdir().unwrap();
        let data = root.path().join("data");
        std::fs::create_dir_all(data.join("disc")).unwrap();
        let same = data.join("disc").join("..");
        for (out, relation) in [
            (same.clone(), "same path"),
            (data.join("report"), "inside"),
            (data.join("new/deeper"), "inside"),
            (root.path().to_path_buf(), "contains"),
        ] {
            let e = check_outside_inputs(&out, &[&data]).unwrap_err();
            assert!(e.to_string().contains(relation), "{out:?}: {e}");
        }
        check_outside_inputs(&root.path().join("elsewhere"), &[&data]).unwrap();
        check_outside_inputs(&root.path().join("data2"), &[&data]).unwrap();
    }

    #[test]
    fn safe_names_never_leave_the_folder() {
        for (raw, want) in [
            ("..", "_."),
            (".", "_"),
            ("", "_"),
            (".hidden", "_hidden"),
            ("a/b", "a_b"),
            ("x y:z", "x_y_z"),
            ("push_0001", "push_0001"),
        ] {
            assert_eq!(safe_name(raw), want, "{raw:?}");
        }
        assert_eq!(safe_relative_path("a/../b"), PathBuf::from("a/_./b"));
        assert_eq!(safe_relative_path("/abs/x"), PathBuf::from("abs/x"));
        for raw in ["..", "../..", "/", "a/../../b", "..\\x"] {
            let p = safe_relative_path(raw);
            assert!(
                p.components().all(|c| matches!(c, Component::Normal(_))),
                "{raw:?} → {p:?}"
            );
        }
    }

    #[test]
    fn unique_names_cannot_collide() {
        let raw: Vec<String> = ["x", "x", "x-1", "X", "..", "."]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let names = unique_names(&raw, false);
        let lower: std::collections::HashSet<String> =
            names.iter().map(|n| n.to_lowercase()).collect();
        assert_eq!(lower.len(), names.len(), "{names:?}");
        assert_eq!(names[2], "x-1", "a unique name keeps itself: {names:?}");
        let paths: Vec<String> = [
            "rect_edges/train/episode_0000",
            "rect_corners/train/episode_0000",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        assert_eq!(unique_names(&paths, true), paths);
    }

    #[test]
    fn output_names_never_replace_reserved_files_or_needed_folders() {
        let raw: Vec<String> = ["summary", "a", "a.json/b", "A", "c/d", "c"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let names = unique_output_names(&raw, true, &[".json", ".mcap"], &["summary.json"]);
        assert_eq!(names.len(), raw.len());
        let mut files = std::collections::HashSet::new();
        for n in &names {
            for s in [".json", ".mcap"] {
                assert!(files.insert(format!("{n}{s}").to_lowercase()), "{names:?}");
            }
        }
        assert!(!files.contains("summary.json"), "{names:?}");
        for f in &files {
            for d in std::path::Path::new(f.as_str()).ancestors().skip(1) {
                let d = d.to_string_lossy().into_owned();
                assert!(!files.contains(&d), "{d} is a file and a folder: {names:?}");
            }
        }
        assert_eq!(names[5], "c", "a unique name keeps itself: {names:?}");
        let dirs = unique_output_names(
            &["summary.json".to_string()],
            false,
            &[""],
            &["summary.json"],
        );
        assert_ne!(dirs[0], "summary.json");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn an_interrupted_swap_is_restored_or_cleared() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        // A swap killed between its renames: no output, the old one aside, its process gone.
        let aside = root.path().join(".out.old-4000000000-1-0");
        std::fs::create_dir(&aside).unwrap();
        std::fs::write(aside.join("keep.txt"), b"old").unwrap();
        let e = OutputDir::create(&target, Overwrite::Refuse).unwrap_err();
        assert!(matches!(e, OutputError::Exists { .. }), "{e}");
        assert_eq!(std::fs::read(target.join("keep.txt")).unwrap(), b"old");
        assert!(!aside.exists());
        // Killed after the second rename: the aside copy is stale and goes.
        std::fs::create_dir(&aside).unwrap();
        recover_interrupted_swap(&target).unwrap();
        assert!(!aside.exists() && target.join("keep.txt").exists());
        // A running process's aside folder is left alone.
        let live = root
            .path()
            .join(format!(".out.old-{}-1-0", std::process::id()));
        std::fs::create_dir(&live).unwrap();
        std::fs::remove_dir_all(&target).unwrap();
        recover_interrupted_swap(&target).unwrap();
        assert!(live.exists() && !target.exists());
    }

    #[cfg(unix)]
    #[test]
    fn devices_and_large_files_are_refused_as_inputs() {
        let e = read_input_file(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        let root = tempfile::tempdir().unwrap();
        let f = root.path().join("big");
        std::fs::write(&f, vec![b'x'; 100]).unwrap();
        assert!(read_input_file(&f, 99)
            .unwrap_err()
            .to_string()
            .contains("more than"));
        assert_eq!(read_input_file(&f, 100).unwrap().len(), 100);
        let e = read_input_file(root.path(), 100).unwrap_err();
        assert!(e.to_string().contains("a folder"), "{e}");
    }
}
