//! Safe, allocation-free handle over the C++ shim in `cpp/shim.cpp` (`ruckig::Ruckig<8>`).
//!
//! The `ruckig` crate's own Rust wrapper is not used on the hot path: its `Ruckig::update`
//! collects three fresh `Vec`s per call (`OutputParameter::sync`), `Trajectory::at_time` returns
//! three `Vec`s, and `InputParameter::apply` builds a new `std::vector` per field. The shim keeps
//! a compile-time 8-DoF Ruckig (array storage) and copies plain `[f64; 8]` arrays in and out.

use std::ptr::NonNull;

// The solver objects that `shim.cpp` calls into live in the `ruckig` crate's compiled library;
// naming the crate makes sure it is linked.
use ruckig as _;

/// Number of degrees of freedom handled by the shim.
pub(crate) const DOFS: usize = 8;

/// Ruckig's `ControlInterface`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i32)]
pub(crate) enum ControlInterface {
    Position = 0,
    Velocity = 1,
}

/// Ruckig's `Synchronization`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i32)]
#[allow(dead_code)] // The full set mirrors Ruckig; the generator uses Phase and None.
pub(crate) enum Synchronization {
    Time = 0,
    TimeIfNecessary = 1,
    Phase = 2,
    None = 3,
}

/// Input of one trajectory calculation; mirrors `PartaRuckigInput` in `shim.cpp`.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub(crate) struct RawInput {
    pub control_interface: ControlInterface,
    pub synchronization: Synchronization,
    pub current_position: [f64; DOFS],
    pub current_velocity: [f64; DOFS],
    pub current_acceleration: [f64; DOFS],
    pub target_position: [f64; DOFS],
    pub target_velocity: [f64; DOFS],
    pub target_acceleration: [f64; DOFS],
    pub max_velocity: [f64; DOFS],
    pub max_acceleration: [f64; DOFS],
    pub max_jerk: [f64; DOFS],
}

impl RawInput {
    pub(crate) const fn zeroed() -> Self {
        Self {
            control_interface: ControlInterface::Position,
            synchronization: Synchronization::Phase,
            current_position: [0.0; DOFS],
            current_velocity: [0.0; DOFS],
            current_acceleration: [0.0; DOFS],
            target_position: [0.0; DOFS],
            target_velocity: [0.0; DOFS],
            target_acceleration: [0.0; DOFS],
            max_velocity: [0.0; DOFS],
            max_acceleration: [0.0; DOFS],
            max_jerk: [0.0; DOFS],
        }
    }
}

#[repr(C)]
struct PartaRuckig {
    _opaque: [u8; 0],
}

unsafe extern "C" {
    fn parta_ruckig_new(delta_time: f64) -> *mut PartaRuckig;
    fn parta_ruckig_free(this: *mut PartaRuckig);
    fn parta_ruckig_dofs() -> usize;
    fn parta_ruckig_calculate(
        this: *mut PartaRuckig,
        input: *const RawInput,
        duration: *mut f64,
    ) -> i32;
    fn parta_ruckig_at_time(
        this: *const PartaRuckig,
        time: f64,
        position: *mut f64,
        velocity: *mut f64,
        acceleration: *mut f64,
    );
    fn parta_ruckig_position_extrema(this: *const PartaRuckig, min: *mut f64, max: *mut f64);
}

/// Ruckig's failure codes (`ruckig::Result` below zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RuckigError {
    /// Generic error (-1).
    Error,
    /// Invalid input, e.g. non-finite values or negative limits (-100).
    InvalidInput,
    /// The trajectory would be longer than Ruckig supports (-101).
    TrajectoryDuration,
    /// Positional limits exceeded (-102, Ruckig Pro only).
    PositionalLimits,
    /// A zero limit conflicts with the requested motion (-104).
    ZeroLimits,
    /// Numerical failure in the execution-time calculation (-110).
    ExecutionTimeCalculation,
    /// Numerical failure in the synchronization calculation (-111).
    SynchronizationCalculation,
    /// A code this binding does not know.
    Unknown(i32),
}

impl RuckigError {
    fn from_code(code: i32) -> Self {
        match code {
            -1 => Self::Error,
            -100 => Self::InvalidInput,
            -101 => Self::TrajectoryDuration,
            -102 => Self::PositionalLimits,
            -104 => Self::ZeroLimits,
            -110 => Self::ExecutionTimeCalculation,
            -111 => Self::SynchronizationCalculation,
            other => Self::Unknown(other),
        }
    }
}

impl std::fmt::Display for RuckigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{self:?}")
    }
}

/// One `ruckig::Ruckig<8>` with its input parameter and its current trajectory.
pub(crate) struct Ruckig8 {
    ptr: NonNull<PartaRuckig>,
}

// SAFETY: the C++ object is owned exclusively by this handle, has no thread affinity and no
// shared state; `&self` methods only read it.
unsafe impl Send for Ruckig8 {}

impl Ruckig8 {
    /// Creates the instance (allocates once). `None` if the C++ allocation failed.
    pub(crate) fn new(delta_time: f64) -> Option<Self> {
        // SAFETY: plain constructor; returns null on allocation failure.
        let dofs = unsafe { parta_ruckig_dofs() };
        debug_assert_eq!(dofs, DOFS);
        if dofs != DOFS {
            return None;
        }
        // SAFETY: as above.
        let ptr = unsafe { parta_ruckig_new(delta_time) };
        NonNull::new(ptr).map(|ptr| Self { ptr })
    }

    /// Calculates a new trajectory; returns its duration [s].
    pub(crate) fn calculate(&mut self, input: &RawInput) -> Result<f64, RuckigError> {
        let mut duration = 0.0;
        // SAFETY: `ptr` is valid and exclusively borrowed; `input` matches the C layout.
        let code = unsafe { parta_ruckig_calculate(self.ptr.as_ptr(), input, &mut duration) };
        if code == 0 {
            Ok(duration)
        } else {
            Err(RuckigError::from_code(code))
        }
    }

    /// [`Ruckig8::calculate`], retried with all limits lowered by 1e-6, then 1e-4 (relative)
    /// when Ruckig fails numerically. Ruckig 0.19.4 fails on inputs a hair away from a boundary
    /// between profile types: e.g. a 0.1 m + 5e-17 m rest-to-rest move with a = 5 m/s²,
    /// j = 50 m/s³ sits on the boundary 2a³/j² = 0.1 m and returns `ExecutionTimeCalculation`.
    /// Lowering the limits moves the boundary away and only makes the motion more conservative.
    pub(crate) fn calculate_robust(&mut self, input: &mut RawInput) -> Result<f64, RuckigError> {
        let first = self.calculate(input);
        let Err(error) = first else {
            return first;
        };
        if error == RuckigError::InvalidInput {
            return first;
        }
        let (v, a, j) = (input.max_velocity, input.max_acceleration, input.max_jerk);
        let mut result = first;
        for factor in [1.0 - 1e-6, 1.0 - 1e-4] {
            input.max_velocity = v.map(|x| x * factor);
            input.max_acceleration = a.map(|x| x * factor);
            input.max_jerk = j.map(|x| x * factor);
            result = self.calculate(input);
            if result.is_ok() {
                break;
            }
        }
        (input.max_velocity, input.max_acceleration, input.max_jerk) = (v, a, j);
        result
    }

    /// Samples the current trajectory at `time` [s] into `p`, `v`, `a`.
    pub(crate) fn at_time(
        &self,
        time: f64,
        p: &mut [f64; DOFS],
        v: &mut [f64; DOFS],
        a: &mut [f64; DOFS],
    ) {
        // SAFETY: `ptr` is valid; each buffer holds DOFS doubles.
        unsafe {
            parta_ruckig_at_time(
                self.ptr.as_ptr(),
                time,
                p.as_mut_ptr(),
                v.as_mut_ptr(),
                a.as_mut_ptr(),
            )
        }
    }

    /// Per-DoF position extrema (min, max) of the current trajectory.
    pub(crate) fn position_extrema(&self, min: &mut [f64; DOFS], max: &mut [f64; DOFS]) {
        // SAFETY: `ptr` is valid; each buffer holds DOFS doubles.
        unsafe {
            parta_ruckig_position_extrema(self.ptr.as_ptr(), min.as_mut_ptr(), max.as_mut_ptr())
        }
    }
}

impl Drop for Ruckig8 {
    fn drop(&mut self) {
        // SAFETY: created by `parta_ruckig_new`, freed exactly once.
        unsafe { parta_ruckig_free(self.ptr.as_ptr()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_to_rest_reaches_target() {
        let mut rk = Ruckig8::new(0.001).expect("alloc");
        let mut input = RawInput::zeroed();
        input.target_position = [0.1, -0.2, 0.3, 0.0, 0.1, 0.0, 0.01, 0.02];
        input.max_velocity = [1.0; DOFS];
        input.max_acceleration = [2.0; DOFS];
        input.max_jerk = [20.0; DOFS];
        let d = rk.calculate(&input).expect("calc");
        assert!(d > 0.0 && d < 5.0);
        let (mut p, mut v, mut a) = ([0.0; DOFS], [0.0; DOFS], [0.0; DOFS]);
        rk.at_time(d, &mut p, &mut v, &mut a);
        for i in 0..DOFS {
            assert!((p[i] - input.target_position[i]).abs() < 1e-9);
            assert!(v[i].abs() < 1e-9);
        }
        let (mut lo, mut hi) = ([0.0; DOFS], [0.0; DOFS]);
        rk.position_extrema(&mut lo, &mut hi);
        assert!((hi[0] - 0.1).abs() < 1e-9 && lo[0].abs() < 1e-9);
    }

    #[test]
    fn invalid_input_is_an_error() {
        let mut rk = Ruckig8::new(0.001).expect("alloc");
        let mut input = RawInput::zeroed();
        input.target_position[0] = f64::NAN;
        input.max_velocity = [1.0; DOFS];
        input.max_acceleration = [1.0; DOFS];
        input.max_jerk = [1.0; DOFS];
        assert_eq!(rk.calculate(&input), Err(RuckigError::InvalidInput));
    }

    #[test]
    fn profile_boundary_failure_is_retried() {
        let mut rk = Ruckig8::new(0.001).expect("alloc");
        let mut input = RawInput::zeroed();
        input.current_position[0] = 0.09999999999999995;
        input.target_position[0] = 0.2;
        input.max_velocity = [1.0; DOFS];
        input.max_acceleration = [5.0; DOFS];
        input.max_jerk = [50.0; DOFS];
        // Ruckig 0.19.4 itself fails here (distance on the 2a³/j² boundary) ...
        assert_eq!(
            rk.calculate(&input),
            Err(RuckigError::ExecutionTimeCalculation)
        );
        // ... the retry with slightly lower limits succeeds and restores the input's limits.
        let d = rk.calculate_robust(&mut input).expect("retry");
        assert!((d - 0.4).abs() < 1e-3, "{d}");
        assert_eq!(input.max_jerk, [50.0; DOFS]);
    }
}
