//! SIGINT and SIGTERM for the whole process, as batch tools treat them.
//!
//! - The first signal is a request to stop. Every signal that follows it
//!   within [`LATER`] is the same request: `timeout` sends its signal to the
//!   child and then to the child's group, a terminal's Ctrl-C reaches the
//!   whole foreground group (a sweep and its children), job managers repeat
//!   theirs. A run stops at its next step boundary with a checkpoint; a
//!   sweep or a chain forwards the request to its children and waits for
//!   theirs.
//! - A signal [`LATER`] or more after the first ends the process at once:
//!   the registered last words run first (a run's record says
//!   `interrupted at step S without a checkpoint`; a parent passes the
//!   signal on to its children), then the process exits with 128 + signal.
//! - While no part of the process polls for the request (a chain's
//!   in-process stage, say), the first signal ends it at once in the same
//!   way, as the default action would.
//!
//! One thread waits for the signals (signal-hook's iterator), so nothing
//! here runs inside a signal handler.

use anyhow::Result;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// A signal this long after the first one ends the process at once.
pub const LATER: Duration = Duration::from_secs(2);

type LastWords = Box<dyn Fn(i32) + Send>;

struct State {
    /// The first signal and when it came.
    first: OnceLock<(i32, Instant)>,
    /// How many parts of the process poll [`requested`] now.
    pollers: AtomicUsize,
    last_words: Mutex<Vec<(u64, LastWords)>>,
    next_id: AtomicU32,
    /// Child processes to pass a signal on to.
    children: Mutex<Vec<u32>>,
    exiting: AtomicBool,
}

static STATE: OnceLock<State> = OnceLock::new();

fn state() -> &'static State {
    STATE.get_or_init(|| State {
        first: OnceLock::new(),
        pollers: AtomicUsize::new(0),
        last_words: Mutex::new(Vec::new()),
        next_id: AtomicU32::new(0),
        children: Mutex::new(Vec::new()),
        exiting: AtomicBool::new(false),
    })
}

static INSTALLED: OnceLock<std::result::Result<(), String>> = OnceLock::new();

/// Starts the signal thread (once per process; later calls do nothing).
pub fn install() -> Result<()> {
    INSTALLED
        .get_or_init(|| {
            let mut sigs = signal_hook::iterator::Signals::new([
                signal_hook::consts::SIGINT,
                signal_hook::consts::SIGTERM,
            ])
            .map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
            std::thread::Builder::new()
                .name("signals".into())
                .spawn(move || {
                    for sig in sigs.forever() {
                        on_signal(sig);
                    }
                })
                .map_err(|e| format!("cannot start the signal thread: {e}"))?;
            Ok(())
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

fn on_signal(sig: i32) {
    let st = state();
    let now = Instant::now();
    let (_, t0) = *st.first.get_or_init(|| (sig, now));
    let first = t0 == now;
    if (first && st.pollers.load(Ordering::SeqCst) == 0) || now.duration_since(t0) >= LATER {
        end_now(sig);
    }
}

/// The last-signal path: the last words, then `_exit(128 + sig)`.
fn end_now(sig: i32) -> ! {
    let st = state();
    if !st.exiting.swap(true, Ordering::SeqCst) {
        let words = st.last_words.lock().unwrap_or_else(|e| e.into_inner());
        for (_, w) in words.iter() {
            w(sig);
        }
        forward(sig);
        eprintln!(
            "{}: ended at once by a second signal (SIG{})",
            program_name(),
            name(sig)
        );
    }
    // Not exit(): atexit handlers (libhdf5's) must not run while the main
    // thread may be inside the library. Every file is written whole and
    // renamed into place, so nothing is left half-written.
    unsafe { libc::_exit(128 + sig) }
}

fn program_name() -> String {
    std::env::args().next().map_or("cavity".into(), |a| {
        std::path::Path::new(&a)
            .file_name()
            .map_or(a.clone(), |n| n.to_string_lossy().into_owned())
    })
}

/// "INT" or "TERM".
pub fn name(sig: i32) -> &'static str {
    match sig {
        signal_hook::consts::SIGINT => "INT",
        signal_hook::consts::SIGTERM => "TERM",
        _ => "?",
    }
}

/// The signal of the stop request, if one came.
pub fn requested() -> Option<i32> {
    state().first.get().map(|&(s, _)| s)
}

/// While alive, a part of the process polls [`requested`] and stops on
/// its own: the first signal does not end the process.
pub struct Polling(());

impl Polling {
    pub fn start() -> Result<Polling> {
        install()?;
        state().pollers.fetch_add(1, Ordering::SeqCst);
        Ok(Polling(()))
    }
}

impl Drop for Polling {
    fn drop(&mut self) {
        state().pollers.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Last words registered for the last-signal path, removed on drop.
pub struct LastWordsGuard(u64);

/// Registers `f` (called with the signal) to run before the process ends
/// at once.
pub fn on_last_signal(f: impl Fn(i32) + Send + 'static) -> LastWordsGuard {
    let st = state();
    let id = st.next_id.fetch_add(1, Ordering::SeqCst) as u64;
    st.last_words
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((id, Box::new(f)));
    LastWordsGuard(id)
}

impl Drop for LastWordsGuard {
    fn drop(&mut self) {
        if let Ok(mut w) = state().last_words.lock() {
            w.retain(|(id, _)| *id != self.0);
        }
    }
}

/// Child `pid` gets the signals of the last-signal path passed on.
pub fn add_child(pid: u32) {
    if let Ok(mut c) = state().children.lock() {
        c.push(pid);
    }
}

pub fn remove_child(pid: u32) {
    if let Ok(mut c) = state().children.lock() {
        c.retain(|&p| p != pid);
    }
}

/// Sends `sig` to every registered child.
pub fn forward(sig: i32) {
    let pids = state()
        .children
        .lock()
        .map(|c| c.clone())
        .unwrap_or_default();
    for pid in pids {
        send(pid, sig);
    }
}

/// Sends `sig` to process `pid` (a child of this process).
pub fn send(pid: u32, sig: i32) {
    // SAFETY: kill(2) has no memory effects; a pid that has exited (and
    // not been reaped) ignores it.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// For a child about to be exec'd: SIGTERM when this process dies (a
/// SIGKILLed sweep or chain leaves no run going on alone; the run then
/// stops at its next step with a checkpoint). Linux only; elsewhere a
/// no-op.
pub fn die_with_parent(cmd: &mut std::process::Command) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: between fork and exec only async-signal-safe calls:
        // prctl, getppid and kill.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent may have died before prctl took effect.
                if libc::getppid() != parent {
                    libc::kill(libc::getpid(), libc::SIGTERM);
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = cmd;
}
