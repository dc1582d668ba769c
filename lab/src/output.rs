//! Output files: checked before any work starts, written under a temporary name beside the
//! destination and renamed over it only once complete.
//!
//! So an existing file is never emptied by a run that then fails (a bad path of another output,
//! a full disk, an interrupt before the end): it keeps its old contents until the new ones are
//! whole, and a rename within one directory replaces it in one step.

use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why an output path is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The extension is not one the output is written as.
    #[error("{path}: expected a {expected} file")]
    Extension {
        /// The path.
        path: String,
        /// The accepted extensions, as text (`.csv or .json`).
        expected: String,
    },
    /// The directory the file would go into does not exist.
    #[error("{path}: the directory {dir} does not exist")]
    NoDirectory {
        /// The path.
        path: String,
        /// Its parent directory.
        dir: String,
    },
    /// A file is wanted where a directory is, or a directory where a file is.
    #[error("{path}: is {is}, expected {expected}")]
    WrongType {
        /// The path.
        path: String,
        /// What it is (`a directory`, `a file`).
        is: &'static str,
        /// What it should be.
        expected: &'static str,
    },
    /// Two outputs of one command are the same file.
    #[error("{first} and {second} are the same file: each output needs its own path")]
    SameFile {
        /// The first output.
        first: String,
        /// The second.
        second: String,
    },
    /// An output is one of the command's inputs: writing it would destroy what is being read.
    #[error("{output} is the input {input}: write the output to another path")]
    IsInput {
        /// The output.
        output: String,
        /// The input it is.
        input: String,
    },
}

fn display(path: &Path) -> String {
    path.display().to_string()
}

fn parent_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Checks a file output: its extension is one of `extensions` (without the dot; empty: any), it
/// is not a directory, and its directory exists.
///
/// # Errors
/// The [`OutputError`] saying which.
pub fn check_file(path: &Path, extensions: &[&str]) -> Result<(), OutputError> {
    if !extensions.is_empty() {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        if !extensions.contains(&ext) {
            let expected = extensions.iter().map(|e| format!(".{e}")).collect::<Vec<_>>().join(" or ");
            return Err(OutputError::Extension { path: display(path), expected });
        }
    }
    if path.is_dir() {
        return Err(OutputError::WrongType { path: display(path), is: "a directory", expected: "a file" });
    }
    let dir = parent_of(path);
    if !dir.is_dir() {
        return Err(OutputError::NoDirectory { path: display(path), dir: display(dir) });
    }
    Ok(())
}

/// Checks a directory output: it is a directory if it exists, else its parent exists (it will
/// be created).
///
/// # Errors
/// The [`OutputError`] saying which.
pub fn check_dir(path: &Path) -> Result<(), OutputError> {
    if path.exists() {
        return if path.is_dir() {
            Ok(())
        } else {
            Err(OutputError::WrongType { path: display(path), is: "a file", expected: "a directory" })
        };
    }
    let dir = parent_of(path);
    if !dir.is_dir() {
        return Err(OutputError::NoDirectory { path: display(path), dir: display(dir) });
    }
    Ok(())
}

/// The path as it will be written: its directory made absolute and canonical, its name kept.
fn resolved(path: &Path) -> PathBuf {
    let dir = parent_of(path);
    let dir = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    match path.file_name() {
        Some(name) => dir.join(name),
        None => dir,
    }
}

/// Whether two paths name one file: the same path once `.`, `..` and links in their directories
/// are resolved, or, when both exist, the same device and inode (a hard link, a link to the file).
fn same_file(a: &Path, b: &Path) -> bool {
    if resolved(a) == resolved(b) {
        return true;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return (x.dev(), x.ino()) == (y.dev(), y.ino());
        }
    }
    false
}

/// Checks that no two of `paths` are the same file (after resolving `.`, `..` and links in
/// their directories; hard links too), nor one inside another (a file output inside a directory
/// output is fine: pass only file paths).
///
/// # Errors
/// [`OutputError::SameFile`] for the first pair.
pub fn check_distinct(paths: &[&Path]) -> Result<(), OutputError> {
    for i in 0..paths.len() {
        for j in i + 1..paths.len() {
            if same_file(paths[i], paths[j]) {
                return Err(OutputError::SameFile { first: display(paths[i]), second: display(paths[j]) });
            }
        }
    }
    Ok(())
}

/// Checks that no output is one of the inputs (the same file as [`check_distinct`] sees it): a
/// command that wrote over its input would lose what it read, and what the input held that the
/// command does not carry over (a bag's other topics).
///
/// # Errors
/// [`OutputError::IsInput`] for the first output that is an input.
pub fn check_not_input(outputs: &[&Path], inputs: &[&Path]) -> Result<(), OutputError> {
    for output in outputs {
        if let Some(input) = inputs.iter().find(|input| same_file(output, input)) {
            return Err(OutputError::IsInput { output: display(output), input: display(input) });
        }
    }
    Ok(())
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A file being written: a temporary file beside `path`, renamed over it by
/// [`AtomicFile::commit`]; dropped uncommitted, it is removed and `path` is untouched.
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    temp: PathBuf,
    file: Option<std::fs::File>,
    committed: bool,
}

impl AtomicFile {
    /// A temporary name beside `path` with the same extension (`.name.pbvs-<pid>-<n>.ext`), so
    /// tools that pick a format by extension (figures) see the right one.
    fn temp_name(path: &Path) -> PathBuf {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let stem = path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        let ext = path.extension().map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
        parent_of(path).join(format!(".{stem}.pbvs-{}-{n}{ext}", std::process::id()))
    }

    /// Opens the temporary file for `path`.
    ///
    /// # Errors
    /// The temporary file cannot be created (no directory, no permission).
    pub fn create(path: &Path) -> io::Result<Self> {
        let temp = Self::temp_name(path);
        let file = std::fs::File::create(&temp)?;
        Ok(Self { path: path.to_path_buf(), temp, file: Some(file), committed: false })
    }

    /// Reserves a temporary path for `path` without opening it, for a writer that opens files
    /// itself (the figure backends); [`AtomicFile::commit`] renames whatever it wrote there.
    #[must_use]
    pub fn reserve(path: &Path) -> Self {
        Self { path: path.to_path_buf(), temp: Self::temp_name(path), file: None, committed: false }
    }

    /// The open temporary file (`None` for a reserved path).
    pub fn file(&mut self) -> Option<&mut std::fs::File> {
        self.file.as_mut()
    }

    /// Takes the open file out (to hand to a writer that owns it); commit still renames.
    pub fn take_file(&mut self) -> Option<std::fs::File> {
        self.file.take()
    }

    /// Where the contents go until the commit.
    #[must_use]
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The destination.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes and renames the temporary file over the destination.
    ///
    /// # Errors
    /// The flush or the rename failed; the destination is then unchanged.
    pub fn commit(mut self) -> io::Result<()> {
        if let Some(f) = self.file.take() {
            f.sync_data()?;
        }
        std::fs::rename(&self.temp, &self.path)?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// Writes `contents` to `path` atomically.
///
/// # Errors
/// Any I/O error; `path` is then unchanged.
pub fn write(path: &Path, contents: &[u8]) -> io::Result<()> {
    use std::io::Write as _;
    let mut f = AtomicFile::create(path)?;
    f.file().expect("created open").write_all(contents)?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("pbvs-output-test-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_uncommitted_file_leaves_the_old_one() {
        let path = dir().join("keep.csv");
        std::fs::write(&path, "old").unwrap();
        {
            let mut f = AtomicFile::create(&path).unwrap();
            std::io::Write::write_all(f.file().unwrap(), b"new, half written").unwrap();
            // dropped without commit: a later error
        }
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        write(&path, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        let leftovers = std::fs::read_dir(dir())
            .unwrap()
            .filter_map(Result::ok)
            .filter(|e| e.file_name().to_string_lossy().contains(".pbvs-"));
        assert_eq!(leftovers.count(), 0, "no temporary file is left behind");
    }

    #[test]
    fn bad_outputs_are_named_before_work() {
        let d = dir();
        assert!(matches!(check_file(&d.join("x.txt"), &["csv", "json"]), Err(OutputError::Extension { .. })));
        assert!(matches!(
            check_file(&d.join("no/such/x.csv"), &["csv"]),
            Err(OutputError::NoDirectory { .. })
        ));
        assert!(matches!(check_file(&d, &[]), Err(OutputError::WrongType { .. })));
        std::fs::write(d.join("plain"), "").unwrap();
        assert!(matches!(check_dir(&d.join("plain")), Err(OutputError::WrongType { .. })));
        assert!(check_dir(&d.join("new-dir")).is_ok());
        let a = d.join("same.mcap");
        let b = d.join(".").join("same.mcap");
        assert!(matches!(check_distinct(&[&a, &b]), Err(OutputError::SameFile { .. })));
        assert!(check_distinct(&[&a, &d.join("other.mcap")]).is_ok());
        // An output that is an input, by another spelling or a hard link, is refused.
        std::fs::write(&a, b"input").unwrap();
        let link = d.join("link.mcap");
        let _ = std::fs::remove_file(&link);
        std::fs::hard_link(&a, &link).unwrap();
        for out in [&a, &b, &link] {
            assert!(matches!(check_not_input(&[out], &[&a]), Err(OutputError::IsInput { .. })), "{out:?}");
        }
        assert!(check_not_input(&[&d.join("new.mcap")], &[&a]).is_ok());
    }
}
