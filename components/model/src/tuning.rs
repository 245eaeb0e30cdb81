//! Allocator and threading settings of the processes that run the networks, set by the
//! project itself so a user's shell does not decide how fast perception runs.
//!
//! - **mimalloc purging after 1 s** (`purge_delay = 1000`): candle allocates fresh tensors
//!   every step; glibc malloc maps and unmaps the large ones each time (page faults, 2.4×
//!   slower training in `../shared/notes/candle-cpu.md`), and mimalloc's default purge returns
//!   them to the OS after 10 ms, just before the next frame needs them again. Never purging
//!   (−1, what this was until 2026-12-18) is as fast but lets resident memory climb: the
//!   spans a frame's tensors land in wander through mimalloc's segments, each stays touched,
//!   and the affordance node held 47 MB resident for 5 MB of live heap after 4 minutes
//!   (69 MB after an hour). A second is longer than any frame or training step, so memory in
//!   use is never purged, and memory left unused goes back (docs/reliability.md, soak; the
//!   cost, within run-to-run noise, in docs/benchmarks.md). The binaries install
//!   `mimalloc::MiMalloc` as their global allocator; [`apply`] sets the option.
//! - **`CANDLE_BARRIER_POOL_SPIN_LIMIT=0`**: candle's worker pool spins 25 000 times before it
//!   parks; on 2 cores shared by six processes the spinning worker takes the core the other
//!   processes (and gemm's own threads) need.
//!
//! - **One candle thread** for the networks ([`Workload::Networks`], `RAYON_NUM_THREADS=1`, which
//!   candle's matmuls read on every call): the matmuls of a 2048-point cloud are thin (≤ 256
//!   columns) and a second thread gains less than its hand-offs cost. Measured on the 2-core
//!   machine (docs/benchmarks.md): perception 13.8 ms with one thread vs 16–18 ms with two,
//!   a training step of 8 clouds 319 ms vs 456 ms. The segmenter and affordance processes also
//!   share the 2 cores with four others. [`Workload::General`] leaves the variable alone,
//!   because rayon's own pools read it too (collection, rendering).
//!
//! A value the user set in the environment wins (`MIMALLOC_PURGE_DELAY`,
//! `CANDLE_BARRIER_POOL_SPIN_LIMIT`), so an experiment can still override either.

use std::ffi::c_long;

/// `mi_option_purge_delay` in mimalloc's `mi_option_e` (`mimalloc.h`, v2 and v3; the Rust
/// bindings do not export it). A test checks the index against the environment variable.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
/// The purge delay [`apply`] sets, ms: longer than a frame or a training step.
pub const PURGE_DELAY: c_long = 1000;
const PURGE_ENV: &str = "MIMALLOC_PURGE_DELAY";
/// The environment variable candle's worker pool reads when it starts.
pub const SPIN_LIMIT_ENV: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

/// The environment variable candle's matmuls (and rayon) read for their thread count.
pub const THREADS_ENV: &str = "RAYON_NUM_THREADS";

/// What a process runs, which decides its thread settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Workload {
    /// The networks (inference or training): one candle thread.
    Networks,
    /// Anything else (collection, rendering, launching): rayon keeps its default.
    General,
}

/// Applies the settings (see the module docs).
///
/// # Safety
/// Call it at the start of `main`, before any thread is spawned and before the first candle
/// operation: it writes the process environment, which is not thread-safe, and candle reads
/// the spin limit once, when its pool starts.
pub unsafe fn apply(workload: Workload) {
    if workload == Workload::Networks && std::env::var_os(THREADS_ENV).is_none() {
        // SAFETY: the caller guarantees no other thread runs yet (see above).
        unsafe { std::env::set_var(THREADS_ENV, "1") };
    }
    if std::env::var_os(PURGE_ENV).is_none() {
        // SAFETY: sets a process-wide integer option; mimalloc allows it at any time.
        unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_DELAY) };
    }
    if std::env::var_os(SPIN_LIMIT_ENV).is_none() {
        // SAFETY: the caller guarantees no other thread runs yet (see above).
        unsafe { std::env::set_var(SPIN_LIMIT_ENV, "0") };
    }
}

/// mimalloc's current purge delay (ms; −1 = never).
pub fn purge_delay() -> c_long {
    // SAFETY: reads a process-wide integer option.
    unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) }
}

/// The settings in force, for benchmark headers and start-up logs.
pub fn describe() -> String {
    format!(
        "candle threads {}, mimalloc purge delay {} ms, {SPIN_LIMIT_ENV}={}",
        candle_core::utils::get_num_threads(),
        purge_delay(),
        std::env::var(SPIN_LIMIT_ENV).unwrap_or_else(|_| "unset (candle: 25000)".into())
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The option index is the one mimalloc reads `MIMALLOC_PURGE_DELAY` into: a child process
    /// started with the variable set reports it through [`purge_delay`].
    #[test]
    fn purge_delay_index_is_the_one_of_the_environment_variable() {
        if let Ok(expected) = std::env::var("PARTA_TUNING_CHILD_EXPECTS") {
            assert_eq!(purge_delay().to_string(), expected);
            return;
        }
        let exe = std::env::current_exe().expect("test binary");
        for value in ["1234", "-1"] {
            let status = std::process::Command::new(&exe)
                .args([
                    "--exact",
                    "tuning::tests::purge_delay_index_is_the_one_of_the_environment_variable",
                    "--nocapture",
                ])
                .env(PURGE_ENV, value)
                .env("PARTA_TUNING_CHILD_EXPECTS", value)
                .status()
                .expect("child");
            assert!(status.success(), "child with {PURGE_ENV}={value} failed");
        }
    }

    /// In a child process (so no other test reads the environment meanwhile): [`apply`] sets
    /// the settings of its workload, and leaves a value the user set.
    #[test]
    fn apply_sets_both_settings_unless_the_user_did() {
        if let Ok(case) = std::env::var("PARTA_TUNING_APPLY_CASE") {
            let workload = if case == "general" {
                Workload::General
            } else {
                Workload::Networks
            };
            // SAFETY: this child runs this one test; nothing else reads the environment.
            unsafe { apply(workload) };
            let spin = std::env::var(SPIN_LIMIT_ENV).expect("spin limit set");
            let threads = std::env::var(THREADS_ENV).ok();
            match case.as_str() {
                "user" => {
                    assert_eq!(purge_delay(), 77);
                    assert_eq!(spin, "5");
                    assert_eq!(threads.as_deref(), Some("2"));
                }
                _ => {
                    assert_eq!(purge_delay(), PURGE_DELAY);
                    assert_eq!(spin, "0");
                    let want = (case == "networks").then_some("1");
                    assert_eq!(threads.as_deref(), want, "{case}");
                }
            }
            assert!(describe().contains(&format!("{SPIN_LIMIT_ENV}={spin}")));
            return;
        }
        let exe = std::env::current_exe().expect("test binary");
        for case in ["networks", "general", "user"] {
            let mut cmd = std::process::Command::new(&exe);
            cmd.args([
                "--exact",
                "tuning::tests::apply_sets_both_settings_unless_the_user_did",
                "--nocapture",
            ])
            .env("PARTA_TUNING_APPLY_CASE", case)
            .env_remove(PURGE_ENV)
            .env_remove(SPIN_LIMIT_ENV)
            .env_remove(THREADS_ENV);
            if case == "user" {
                cmd.env(PURGE_ENV, "77")
                    .env(SPIN_LIMIT_ENV, "5")
                    .env(THREADS_ENV, "2");
            }
            assert!(cmd.status().expect("child").success(), "case {case}");
        }
    }
}
