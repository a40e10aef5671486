//! The claim of one run on a study folder.
//!
//! Two `caaps run` on one folder would write the same files at once. The
//! first takes `<folder>/.lock` (created exclusively, holding its pid); a
//! second run is refused while that process lives, and takes the lock over,
//! saying so, when it is gone (a killed run leaves its lock behind).

use std::io::Write as _;
use std::path::{Path, PathBuf};

use super::error::{ExperimentError, Result};
use super::study::layout;
use super::study::observer::{StudyEvent, StudyObserver};

/// An exclusive claim on a folder, released when dropped.
#[derive(Debug)]
pub struct FolderLock {
    path: PathBuf,
    /// Whether this value created the lock file (and so removes it). A
    /// second claim by the same process (a library user opening a study
    /// twice) shares the first one's.
    owned: bool,
}

impl FolderLock {
    /// Claims `dir` (which must exist). A lock left by a process that is
    /// gone is taken over, telling `obs` ([`StudyEvent::LockTakenOver`]).
    ///
    /// # Errors
    ///
    /// When another live process holds the folder (naming its pid and the
    /// lock file), or the lock file cannot be written.
    pub fn acquire(dir: &Path, obs: &mut dyn StudyObserver) -> Result<Self> {
        let path = layout::Layout::new(dir).lock();
        let me = std::process::id();
        for _ in 0..8 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    writeln!(f, "{me}").map_err(|e| ExperimentError::io("writing", &path, e))?;
                    return Ok(FolderLock { path, owned: true });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let text = std::fs::read_to_string(&path).unwrap_or_default();
                    match text.trim().parse::<u32>() {
                        Ok(pid) if pid == me => return Ok(FolderLock { path, owned: false }),
                        Ok(pid) if alive(pid) => {
                            return Err(ExperimentError::InUse {
                                dir: dir.to_path_buf(),
                                lock: path,
                                pid,
                            });
                        }
                        _ => {
                            obs.event(&StudyEvent::LockTakenOver {
                                lock: &path,
                                holder: if text.trim().is_empty() {
                                    "no pid"
                                } else {
                                    text.trim()
                                },
                            });
                            // Another run may take it over at the same time:
                            // whoever creates the file next wins.
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => return Err(ExperimentError::io("creating", &path, e)),
            }
        }
        Err(ExperimentError::LockContended { lock: path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        if self.owned {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Whether process `pid` is alive (Linux: `/proc/<pid>`; elsewhere every
/// pid counts as alive, so a stale lock must be removed by hand).
fn alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::study::observer::Quiet;

    #[test]
    fn a_live_owner_is_refused_and_a_dead_one_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let lock = dir.path().join(".lock");
        // pid 1 is always alive.
        std::fs::write(&lock, "1\n").unwrap();
        let e = FolderLock::acquire(dir.path(), &mut Quiet)
            .unwrap_err()
            .to_string();
        assert!(e.contains("pid 1") && e.contains(".lock"), "{e}");
        // A pid above any pid_max is a dead process.
        std::fs::write(&lock, "4294967294\n").unwrap();
        let mut taken = Vec::new();
        let mut log = |e: &StudyEvent<'_>| {
            if let StudyEvent::LockTakenOver { holder, .. } = e {
                taken.push(holder.to_string());
            }
        };
        let l = FolderLock::acquire(dir.path(), &mut log).unwrap();
        assert_eq!(taken, ["4294967294"]);
        assert_eq!(
            std::fs::read_to_string(&lock).unwrap().trim(),
            std::process::id().to_string()
        );
        // The same process may claim it again; the first claim releases it.
        let again = FolderLock::acquire(dir.path(), &mut Quiet).unwrap();
        drop(again);
        assert!(lock.exists());
        drop(l);
        assert!(!lock.exists());
        // An empty or garbled lock file (a torn write) is stale too.
        std::fs::write(&lock, "").unwrap();
        assert!(FolderLock::acquire(dir.path(), &mut Quiet).is_ok());
    }
}
