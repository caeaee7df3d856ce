//! SIGINT and SIGTERM as a flag that long runs poll: `tether simulate` stops at its next step
//! and writes what it has; `tether sweep` starts no new case, stops its running cases at their
//! next step and writes every row ([`crate::sweep::run_into`]).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use crate::error::Error;

/// The number of the first watched signal that came (0: none yet). Cloning shares the flag;
/// [`Interrupt::default`] is a flag no signal sets (a run that only stops by itself).
#[derive(Debug, Clone, Default)]
pub struct Interrupt(Arc<AtomicUsize>);

impl Interrupt {
    /// Watches SIGINT and SIGTERM: the first one sets the flag (and nothing else); a second
    /// one ends the process at once, as the signal would.
    pub fn watch() -> Result<Interrupt, Error> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        use signal_hook::flag;
        let which = Arc::new(AtomicUsize::new(0));
        let armed = Arc::new(AtomicBool::new(false));
        for signal in [SIGINT, SIGTERM] {
            // The default action must be registered first: it sees `armed` before this signal
            // sets it.
            flag::register_conditional_default(signal, Arc::clone(&armed))
                .and_then(|_| flag::register(signal, Arc::clone(&armed)))
                .and_then(|_| flag::register_usize(signal, Arc::clone(&which), signal as usize))
                .map_err(|e| Error::Usage {
                    reason: format!("cannot watch signal {signal}: {e}"),
                })?;
        }
        Ok(Interrupt(which))
    }

    /// Sets the flag as SIGINT arriving would (a signal that came first stays): for a caller
    /// that watches for Ctrl-C its own way, as the Python binding does through Python's
    /// handler.
    pub fn set_sigint(&self) {
        let sigint = signal_hook::consts::SIGINT as usize;
        let _ = self
            .0
            .compare_exchange(0, sigint, Ordering::SeqCst, Ordering::SeqCst);
    }

    /// Whether a signal came.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed) != 0
    }

    /// The signal that came: its number and name (`SIGINT`, `SIGTERM`).
    pub fn signal(&self) -> Option<(i32, &'static str)> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            n => Some((
                n as i32,
                signal_hook::low_level::signal_name(n as i32).unwrap_or("a signal"),
            )),
        }
    }

    /// The signal's name, if one came.
    pub fn name(&self) -> Option<&'static str> {
        self.signal().map(|(_, name)| name)
    }
}
