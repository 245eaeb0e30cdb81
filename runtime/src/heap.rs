//! What a process holds on its heap, counted by the process itself.
//!
//! Resident memory (RSS) alone cannot tell a leak from an allocator that keeps freed pages:
//! the perception nodes' RSS rose by tens of MB over an hour while their work stayed the same.
//! [`Counting`] wraps the process's global allocator and keeps three process-wide counters
//! (bytes live now, the most ever live, and allocations made), so a node's summary line can
//! print `heap_live_mb` next to its RSS and a soak can assert the first flat and the second
//! bounded.
//!
//! ```no_run
//! #[global_allocator]
//! static ALLOCATOR: parta_runtime::heap::Counting<std::alloc::System> =
//!     parta_runtime::heap::Counting::new(std::alloc::System);
//!
//! fn main() {
//!     let usage = parta_runtime::heap::usage().expect("installed");
//!     println!("{} bytes live", usage.live_bytes);
//! }
//! ```
//!
//! The counters are relaxed atomics: two uncontended adds per allocation, no lock and no
//! allocation inside the allocator, so the real-time paths keep their guarantees.

use std::alloc::{GlobalAlloc, Layout};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

/// A global allocator that forwards to `A` and counts what is live.
///
/// Install it once per binary with `#[global_allocator]`; [`usage`] then reads the counters.
/// The counters are process-wide, so two `Counting` statics in one process (which Rust does
/// not allow anyway) would share them.
#[derive(Debug)]
pub struct Counting<A> {
    inner: A,
}

impl<A> Counting<A> {
    /// Wraps `inner`.
    pub const fn new(inner: A) -> Self {
        Self { inner }
    }
}

fn added(bytes: usize) {
    let live = LIVE.fetch_add(bytes, Ordering::Relaxed) + bytes;
    PEAK.fetch_max(live, Ordering::Relaxed);
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    // One load per allocation; stores only until the first one has been seen.
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
}

fn removed(bytes: usize) {
    LIVE.fetch_sub(bytes, Ordering::Relaxed);
}

// SAFETY: every call forwards to `inner` with the caller's arguments unchanged; the counters
// are atomics, so the wrapper adds no allocation, lock or aliasing of its own.
unsafe impl<A: GlobalAlloc> GlobalAlloc for Counting<A> {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc` is passed on unchanged.
        let ptr = unsafe { self.inner.alloc(layout) };
        if !ptr.is_null() {
            added(layout.size());
        }
        ptr
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `alloc`.
        let ptr = unsafe { self.inner.alloc_zeroed(layout) };
        if !ptr.is_null() {
            added(layout.size());
        }
        ptr
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator (the caller's contract), hence from `inner`.
        unsafe { self.inner.dealloc(ptr, layout) };
        removed(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as `dealloc`; `inner` keeps the old block when it returns null.
        let moved = unsafe { self.inner.realloc(ptr, layout, new_size) };
        if !moved.is_null() {
            removed(layout.size());
            added(new_size);
        }
        moved
    }
}

/// The heap counters at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct HeapUsage {
    /// Bytes allocated and not yet freed.
    pub live_bytes: usize,
    /// The most bytes ever live at once since the process started.
    pub peak_bytes: usize,
    /// Allocations made since the process started (a `realloc` counts as one).
    pub allocations: u64,
}

impl HeapUsage {
    /// Live bytes in MiB, for summary lines.
    pub fn live_mib(&self) -> f64 {
        self.live_bytes as f64 / (1024.0 * 1024.0)
    }

    /// Peak bytes in MiB.
    pub fn peak_mib(&self) -> f64 {
        self.peak_bytes as f64 / (1024.0 * 1024.0)
    }
}

/// The counters, or `None` when the binary did not install [`Counting`] (a process that
/// allocated nothing through it cannot tell what it holds).
pub fn usage() -> Option<HeapUsage> {
    INSTALLED.load(Ordering::Relaxed).then(|| HeapUsage {
        live_bytes: LIVE.load(Ordering::Relaxed),
        peak_bytes: PEAK.load(Ordering::Relaxed),
        allocations: ALLOCATIONS.load(Ordering::Relaxed),
    })
}

/// This process's resident set, in bytes, split as the kernel counts it (`/proc/self/status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Resident {
    /// Private memory: heap, stacks, anonymous mappings (`RssAnon`).
    pub anonymous_bytes: u64,
    /// Pages of shared memory mapped and touched, iceoryx2's segments among them
    /// (`RssShmem`): bounded by the segments' sizes, not by how long the process runs.
    pub shared_bytes: u64,
    /// Mapped files: the executable, libraries, memory-mapped weights (`RssFile`).
    pub file_bytes: u64,
}

impl Resident {
    /// Reads `/proc/{pid}/status`; `None` where there is no procfs or no such process.
    pub fn of(pid: u32) -> Option<Self> {
        Self::parse(&std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?)
    }

    /// This process's.
    pub fn current() -> Option<Self> {
        Self::of(std::process::id())
    }

    /// Parses the text of a `/proc/PID/status` file; `None` when a field is missing.
    pub fn parse(status: &str) -> Option<Self> {
        let kib = |key: &str| -> Option<u64> {
            status
                .lines()
                .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))
                .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
                .map(|k| k * 1024)
        };
        Some(Self {
            anonymous_bytes: kib("RssAnon")?,
            shared_bytes: kib("RssShmem")?,
            file_bytes: kib("RssFile")?,
        })
    }

    /// Private memory in MiB.
    pub fn anonymous_mib(&self) -> f64 {
        self.anonymous_bytes as f64 / (1024.0 * 1024.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_three_resident_fields_of_a_status_file() {
        let status = "Name:\tparta-sensor\nVmRSS:\t   30000 kB\nRssAnon:\t   14712 kB\n\
                      RssFile:\t    6992 kB\nRssShmem:\t    5904 kB\n";
        let resident = Resident::parse(status).expect("fields");
        assert_eq!(
            resident,
            Resident {
                anonymous_bytes: 14712 * 1024,
                shared_bytes: 5904 * 1024,
                file_bytes: 6992 * 1024,
            }
        );
        assert!(Resident::parse("VmRSS:\t1 kB\nRssAnon:\t1 kB\n").is_none());
    }

    #[test]
    fn this_process_has_a_resident_set() {
        let resident = Resident::current().expect("procfs");
        assert!(resident.anonymous_bytes > 0 && resident.file_bytes > 0);
    }

    /// The counters through a `Counting<System>` called directly (the test binary's global
    /// allocator is the default one, so nothing else moves them here).
    #[test]
    fn counts_live_peak_and_allocations_through_alloc_realloc_and_dealloc() {
        let counting = Counting::new(std::alloc::System);
        let before = (
            LIVE.load(Ordering::Relaxed),
            ALLOCATIONS.load(Ordering::Relaxed),
        );
        let layout = Layout::from_size_align(1000, 8).expect("layout");
        // SAFETY: a valid non-zero layout; each block is freed with the layout it has.
        unsafe {
            let a = counting.alloc(layout);
            assert!(!a.is_null());
            assert_eq!(LIVE.load(Ordering::Relaxed), before.0 + 1000);
            let b = counting.alloc_zeroed(layout);
            assert_eq!(*b, 0);
            assert_eq!(LIVE.load(Ordering::Relaxed), before.0 + 2000);
            let peak = PEAK.load(Ordering::Relaxed);
            assert!(peak >= before.0 + 2000);
            let a = counting.realloc(a, layout, 3000);
            assert_eq!(LIVE.load(Ordering::Relaxed), before.0 + 4000);
            counting.dealloc(a, Layout::from_size_align(3000, 8).expect("layout"));
            counting.dealloc(b, layout);
        }
        assert_eq!(LIVE.load(Ordering::Relaxed), before.0);
        assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), before.1 + 3);
        // Nothing else in this test binary goes through a `Counting`: the counters started
        // at zero, and the most live at once was after the realloc (3000 + 1000 bytes).
        assert_eq!(before, (0, 0));
        assert_eq!(PEAK.load(Ordering::Relaxed), 4000);
        let usage = usage().expect("installed by the first allocation");
        assert_eq!(
            (usage.live_bytes, usage.peak_bytes, usage.allocations),
            (0, 4000, 3)
        );
    }

    #[test]
    fn sizes_in_mebibytes() {
        let usage = HeapUsage {
            live_bytes: 3 << 19,
            peak_bytes: 5 << 20,
            allocations: 1,
        };
        assert_eq!((usage.live_mib(), usage.peak_mib()), (1.5, 5.0));
        let resident = Resident {
            anonymous_bytes: 7 << 19,
            ..Resident::default()
        };
        assert_eq!(resident.anonymous_mib(), 3.5);
    }
}
