//! Cooperative stopping on a signal.
//!
//! A program that wants Ctrl-C (SIGINT) and SIGTERM to end a run cleanly
//! registers [`flag`] with its signal handler (the `caaps` binary does it
//! with `signal-hook`, storing the signal's number). The [`Executor`]
//! checks the flag before every iteration: when it is set, the executor
//! writes the checkpoint it has and returns [`CoreError::Interrupted`], so
//! rerunning the same command resumes where the run stopped. Long loops
//! without a checkpoint (evaluation, distillation rounds) call [`check`]
//! between units of work and stop the same way, losing only the unit in
//! progress.
//!
//! caaps-core installs no handler itself: a library must not take a
//! process's signals.
//!
//! ```
//! use std::sync::Arc;
//! use std::sync::atomic::{AtomicUsize, Ordering};
//!
//! // A private flag, as a test or an embedding program would use.
//! let flag = Arc::new(AtomicUsize::new(0));
//! assert!(caaps_core::stop::check_flag(&flag, "evaluation").is_ok());
//! flag.store(15, Ordering::SeqCst);
//! let e = caaps_core::stop::check_flag(&flag, "evaluation").unwrap_err();
//! assert!(e.to_string().contains("SIGTERM"), "{e}");
//! ```
//!
//! [`Executor`]: crate::Executor

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, LazyLock};

use crate::error::{CoreError, Result};

static STOP: LazyLock<Arc<AtomicUsize>> = LazyLock::new(|| Arc::new(AtomicUsize::new(0)));

/// The process-wide stop flag: 0 while running, else the number of the
/// signal that asked the run to stop. Hand it to a signal handler (for
/// example `signal_hook::flag::register_usize(SIGTERM, flag(), 15)`).
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::stop;
/// // Every call hands out the same flag, the one `requested` reads.
/// assert!(Arc::ptr_eq(&stop::flag(), &stop::flag()));
/// assert_eq!(stop::requested_on(&stop::flag()), stop::requested());
/// ```
pub fn flag() -> Arc<AtomicUsize> {
    Arc::clone(&STOP)
}

/// Asks every run of this process to stop at its next check, as a signal
/// would (`signal` is reported in the error; 0 is taken as 1).
///
/// The flag stays set for the rest of the process: there is no reset.
///
/// # Examples
///
/// ```standalone_crate
/// use caaps_core::stop;
/// assert_eq!(stop::requested(), None);
/// stop::request(15); // what the SIGTERM handler of a binary does
/// assert_eq!(stop::requested(), Some(15));
/// let e = stop::check("evaluation").unwrap_err();
/// assert_eq!(e.to_string(), "interrupted by SIGTERM during evaluation");
/// ```
pub fn request(signal: usize) {
    STOP.store(signal.max(1), Ordering::SeqCst);
}

/// The signal that asked the process to stop, if any.
///
/// # Examples
///
/// ```
/// // Nothing has asked this process to stop.
/// assert_eq!(caaps_core::stop::requested(), None);
/// ```
pub fn requested() -> Option<usize> {
    requested_on(&STOP)
}

/// The signal stored in `flag`, if any.
///
/// # Examples
///
/// ```
/// use std::sync::atomic::{AtomicUsize, Ordering};
/// use caaps_core::stop::requested_on;
/// let flag = AtomicUsize::new(0);
/// assert_eq!(requested_on(&flag), None);
/// flag.store(2, Ordering::SeqCst);
/// assert_eq!(requested_on(&flag), Some(2));
/// ```
pub fn requested_on(flag: &AtomicUsize) -> Option<usize> {
    match flag.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// `Err(CoreError::Interrupted)` naming `during` if the process-wide flag
/// is set.
///
/// # Errors
///
/// [`CoreError::Interrupted`] when a stop was requested.
///
/// # Examples
///
/// A long loop without a checkpoint checks between units of work:
///
/// ```
/// let mut done = 0;
/// for _unit in 0..3 {
///     caaps_core::stop::check("distillation round")?;
///     done += 1;
/// }
/// assert_eq!(done, 3); // nothing asked this process to stop
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn check(during: &str) -> Result<()> {
    check_flag(&STOP, during)
}

/// [`check`] on a given flag.
///
/// # Errors
///
/// [`CoreError::Interrupted`] when `flag` is set.
///
/// # Examples
///
/// ```
/// use std::sync::atomic::{AtomicUsize, Ordering};
/// use caaps_core::{CoreError, stop::check_flag};
/// let flag = AtomicUsize::new(0);
/// assert!(check_flag(&flag, "evaluation").is_ok());
/// flag.store(2, Ordering::SeqCst);
/// let e = check_flag(&flag, "evaluation").unwrap_err();
/// assert!(matches!(e, CoreError::Interrupted { signal: 2, checkpoint: None, .. }));
/// assert_eq!(e.to_string(), "interrupted by SIGINT during evaluation");
/// ```
pub fn check_flag(flag: &AtomicUsize, during: &str) -> Result<()> {
    match requested_on(flag) {
        None => Ok(()),
        Some(signal) => Err(CoreError::Interrupted {
            signal,
            during: during.to_string(),
            checkpoint: None,
        }),
    }
}

/// The conventional name of a signal number (`SIGINT`, `SIGTERM`, ...).
///
/// # Examples
///
/// ```
/// use caaps_core::stop::signal_name;
/// assert_eq!(signal_name(2), "SIGINT");
/// assert_eq!(signal_name(15), "SIGTERM");
/// assert_eq!(signal_name(10), "signal 10"); // no name for the rest
/// ```
pub fn signal_name(signal: usize) -> String {
    match signal {
        1 => "SIGHUP".into(),
        2 => "SIGINT".into(),
        3 => "SIGQUIT".into(),
        15 => "SIGTERM".into(),
        s => format!("signal {s}"),
    }
}
