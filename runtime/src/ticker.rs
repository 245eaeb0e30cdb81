//! A periodic timer on Linux `timerfd` for control loops.
//!
//! iceoryx2's WaitSet intervals ride on the epoll timeout, which has millisecond granularity:
//! a 1 kHz loop on them wakes anywhere in [0, 1 ms) late and merges ticks. A [`Ticker`] is a
//! file descriptor that becomes readable at `start + k · period` exactly (absolute
//! `CLOCK_MONOTONIC` times, so no drift); attached to a WaitSet as a *notification* it wakes
//! the loop within the scheduler's latency of each due time.
//!
//! ```
//! let ticker = parta_runtime::Ticker::new(std::time::Duration::from_millis(1)).unwrap();
//! let events = parta_runtime::EventLoop::new().unwrap();
//! let tick = events.on_ticker(&ticker).unwrap();
//! let mut ticks = 0;
//! events
//!     .run(None, |woken| {
//!         if woken.by(&tick) {
//!             ticks += ticker.take_expirations();
//!         }
//!         if ticks >= 3 {
//!             parta_runtime::CallbackProgression::Stop
//!         } else {
//!             parta_runtime::CallbackProgression::Continue
//!         }
//!     })
//!     .unwrap();
//! ```

use std::time::Duration;

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};

use crate::{RuntimeError, now_ns};

/// A periodic `timerfd` (see the module docs).
#[derive(Debug)]
pub struct Ticker {
    fd: FileDescriptor,
    period_ns: u64,
    start_ns: u64,
}

fn timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    }
}

impl Ticker {
    /// A ticker whose first expiry is one `period` from now.
    pub fn new(period: Duration) -> Result<Self, RuntimeError> {
        Self::starting_at(now_ns() + period.as_nanos() as u64, period)
    }

    /// A ticker expiring at `start_ns + k · period` (`CLOCK_MONOTONIC` ns), k = 0, 1, ...
    pub fn starting_at(start_ns: u64, period: Duration) -> Result<Self, RuntimeError> {
        let period_ns = period.as_nanos() as u64;
        if period_ns == 0 {
            return Err(RuntimeError::InvalidName {
                name: "ticker period".into(),
                reason: "must be > 0".into(),
            });
        }
        // SAFETY: plain syscalls; the fd is checked before use and owned by `FileDescriptor`.
        let raw = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        let fd = FileDescriptor::new(raw).ok_or_else(|| {
            RuntimeError::ipc("timerfd", "ticker", std::io::Error::last_os_error())
        })?;
        let spec = libc::itimerspec {
            it_interval: timespec(period_ns),
            it_value: timespec(start_ns.max(1)),
        };
        // SAFETY: `raw` is the valid timerfd just created; `spec` outlives the call.
        let rc = unsafe {
            libc::timerfd_settime(raw, libc::TFD_TIMER_ABSTIME, &spec, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(RuntimeError::ipc(
                "timerfd_settime",
                "ticker",
                std::io::Error::last_os_error(),
            ));
        }
        Ok(Self {
            fd,
            period_ns,
            start_ns,
        })
    }

    /// How many periods expired since the last call (0 if none); clears the readiness.
    /// Never blocks, never allocates.
    pub fn take_expirations(&self) -> u64 {
        let mut count = 0u64;
        // SAFETY: reads 8 bytes into a u64 from our own non-blocking timerfd.
        let n = unsafe {
            libc::read(
                self.fd.native_handle(),
                (&mut count as *mut u64).cast(),
                core::mem::size_of::<u64>(),
            )
        };
        if n == core::mem::size_of::<u64>() as isize {
            count
        } else {
            0
        }
    }

    /// Sleeps until at least one period has expired and returns the expirations (≥ 1), or
    /// `None` once SIGINT/SIGTERM has arrived (before or during the sleep; the request is
    /// consumed, as by [`termination_requested`](crate::termination_requested)). Any other
    /// signal that cuts the sleep short (a SIGSTOP/SIGCONT, a profiler's) resumes it, so a
    /// wake is always a period boundary. Never allocates.
    pub fn wait(&self) -> Option<u64> {
        loop {
            if crate::termination_requested() {
                return None;
            }
            let mut pollfd = libc::pollfd {
                // SAFETY: the descriptor lives as long as `self`.
                fd: unsafe { self.fd.native_handle() },
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd; poll returns early (EINTR) on a signal, never restarted.
            let ready = unsafe { libc::poll(&mut pollfd, 1, -1) };
            if ready > 0 {
                // Readable but read as 0 only if another reader raced us; sleep again then.
                let expirations = self.take_expirations();
                if expirations > 0 {
                    return Some(expirations);
                }
            }
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The first expiry (`CLOCK_MONOTONIC` ns).
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }
}

impl FileDescriptorBased for Ticker {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for Ticker {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expires_on_schedule_and_counts_missed_periods() {
        let period = 1_000_000;
        let start = now_ns() + 20 * period;
        let ticker = Ticker::starting_at(start, Duration::from_nanos(period)).unwrap();
        // Expirations due by time t: one at the start, one per whole period after it. The
        // bounds come from clock readings around the read, not from how long a sleep took,
        // so a loaded machine that oversleeps only moves both bounds.
        let due = |t: u64| {
            if t < start {
                0
            } else {
                (t - start) / period + 1
            }
        };
        let before = now_ns();
        let n = ticker.take_expirations();
        let after = now_ns();
        assert!(
            (due(before)..=due(after)).contains(&n),
            "{n} before the start"
        );
        std::thread::sleep(Duration::from_nanos(30 * period));
        let read_from = now_ns();
        let n = ticker.take_expirations();
        let after = now_ns();
        assert!(due(read_from) >= 10, "slept past ten periods");
        assert!(
            (due(read_from)..=due(after)).contains(&n),
            "{n} expirations, {} to {} due",
            due(read_from),
            due(after)
        );
        // Reading clears them: only what fell due after that read is counted (at least ten
        // fewer than all of them).
        let n = ticker.take_expirations();
        let after = now_ns();
        assert!(n <= due(after) - due(read_from), "{n} after clearing");
    }

    #[test]
    fn wait_sleeps_until_the_next_expiry() {
        let ticker = Ticker::new(Duration::from_millis(3)).unwrap();
        let before = now_ns();
        assert_eq!(ticker.wait(), Some(1));
        let waited = now_ns() - before;
        assert!(waited >= 2_500_000, "woke after {waited} ns");
    }

    extern "C" fn ignore(_: libc::c_int) {}

    /// A signal that is not a termination request (here SIGUSR2 with a handler, installed
    /// without `SA_RESTART`, so poll fails with EINTR) does not end the sleep early.
    #[test]
    fn a_signal_that_interrupts_the_sleep_resumes_it() {
        // SAFETY: installs a handler that does nothing for SIGUSR2, which nothing else in the
        // test binary uses; `action` is fully initialised before the call.
        unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = ignore as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            assert_eq!(
                libc::sigaction(libc::SIGUSR2, &action, core::ptr::null_mut()),
                0
            );
        }
        let period = Duration::from_millis(200);
        let ticker = Ticker::new(period).unwrap();
        // SAFETY: the id of the calling thread, which outlives the signaller (joined below).
        let waiter = unsafe { libc::pthread_self() };
        let signaller = std::thread::spawn(move || {
            for _ in 0..5 {
                std::thread::sleep(Duration::from_millis(10));
                // SAFETY: `waiter` is alive: it joins this thread after its wait.
                unsafe { libc::pthread_kill(waiter, libc::SIGUSR2) };
            }
        });
        let before = now_ns();
        let expirations = ticker.wait();
        let waited = now_ns() - before;
        signaller.join().unwrap();
        assert!(matches!(expirations, Some(n) if n >= 1), "{expirations:?}");
        assert!(
            waited >= 190_000_000,
            "woke after {waited} ns, before the period"
        );
    }

    #[test]
    fn zero_period_is_refused() {
        assert!(Ticker::new(Duration::ZERO).is_err());
    }
}
