//! The lock of an output directory: `DIR/.cavity.lock`, held (flock) by the
//! one `cavity run`, `sweep` or `reproduce` that writes DIR, and holding
//! that process's pid and command line. A second command into DIR is
//! refused at once, naming the holder. The lock ends with the process
//! (the kernel releases a flock when its file closes, a SIGKILL included);
//! the file is removed when the holder lets go of it.

use anyhow::{Result, bail};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::MetadataExt;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

pub const LOCK_FILE: &str = ".cavity.lock";

pub struct OutLock {
    file: File,
    path: PathBuf,
    /// The file also goes when a last signal ends the process at once.
    _last_words: crate::workflow::signals::LastWordsGuard,
}

/// This process's command line, quoted for a shell.
pub fn command_line() -> String {
    std::env::args()
        .map(|a| crate::workflow::slurm::quote(&a))
        .collect::<Vec<_>>()
        .join(" ")
}

impl OutLock {
    /// Locks `dir` (which must exist) for this process, or refuses: DIR is
    /// written by pid N (its command).
    pub fn acquire(dir: &Path) -> Result<OutLock> {
        let path = dir.join(LOCK_FILE);
        // A holder that lets go unlinks the file; one that opened it just
        // before would then hold a lock on a file no one else sees, so the
        // lock counts only if the path still names the locked file.
        for _ in 0..100 {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| anyhow::anyhow!("{}: cannot open the lock: {e}", path.display()))?;
            // SAFETY: flock on a file descriptor this function owns.
            let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
            if rc != 0 {
                let err = std::io::Error::last_os_error();
                if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                    let mut holder = String::new();
                    let _ = file.read_to_string(&mut holder);
                    let holder = holder.trim();
                    bail!(
                        "{}: the directory is in use by another cavity process ({}): refused; \
                         wait for it to end, or stop it (kill -INT with its pid) and rerun",
                        dir.display(),
                        if holder.is_empty() {
                            "it has not said which yet".to_string()
                        } else {
                            holder.to_string()
                        }
                    );
                }
                bail!("{}: cannot lock: {err}", path.display());
            }
            let same = match (file.metadata(), std::fs::metadata(&path)) {
                (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
                _ => false,
            };
            if !same {
                continue;
            }
            file.set_len(0)?;
            file.seek(SeekFrom::Start(0))?;
            writeln!(file, "pid {}: {}", std::process::id(), command_line())?;
            file.flush()?;
            let p = path.clone();
            let last_words = crate::workflow::signals::on_last_signal(move |_| {
                let _ = std::fs::remove_file(&p);
            });
            return Ok(OutLock {
                file,
                path,
                _last_words: last_words,
            });
        }
        bail!(
            "{}: cannot take the lock (it keeps changing)",
            path.display()
        )
    }
}

impl std::fmt::Debug for OutLock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "OutLock({})", self.path.display())
    }
}

impl Drop for OutLock {
    fn drop(&mut self) {
        // Unlinked while still locked, then closed (which unlocks).
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.set_len(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_with_the_first_ones_pid() {
        let d = tempfile::tempdir().unwrap();
        let a = OutLock::acquire(d.path()).unwrap();
        // flock locks belong to open files: a second open in this process
        // conflicts as another process's would.
        let e = OutLock::acquire(d.path()).unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        assert!(e.contains("in use"), "{e}");
        drop(a);
        assert!(!d.path().join(LOCK_FILE).exists());
        let _b = OutLock::acquire(d.path()).unwrap();
    }
}
