//! Shared checks of emitted setpoint streams.
#![allow(dead_code)]

use nalgebra::{Quaternion, UnitQuaternion};
use parta_motion::{
    CycleInput, MotionGenerator, MotionState, Progress, Setpoint, TrajectoryConfig,
};

/// Relative tolerance on every limit check: rounding only (samples are exact evaluations of
/// Ruckig's piecewise-polynomial trajectory, so finite differences are weighted averages of the
/// true velocity / acceleration / jerk and cannot exceed the limits except by rounding).
pub const REL_TOL: f64 = 1e-6;
/// Absolute slack per derivative order (m/s, m/s², m/s³ or rad/…): float rounding of ~1e-15 in
/// positions divided by dt, dt², dt³ at dt = 1 ms.
pub const ABS_TOL: [f64; 3] = [1e-9, 1e-6, 1e-3];

pub fn quat(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// Runs `n` cycles, pushing each setpoint; stops early once at rest when `until_rest`.
pub fn run(
    generator: &mut MotionGenerator,
    now: &mut f64,
    n: usize,
    until_rest: bool,
    stream: &mut Vec<Setpoint>,
) -> Progress {
    let mut sp = Setpoint::default();
    let mut progress = generator.progress();
    for _ in 0..n {
        *now += generator.config().cycle_time;
        progress = generator.update(
            &CycleInput {
                now: *now,
                contact: false,
            },
            &mut sp,
        );
        stream.push(sp);
        if until_rest
            && matches!(
                progress.state,
                MotionState::Done | MotionState::Stopped(_) | MotionState::Idle
            )
        {
            break;
        }
    }
    progress
}

/// Checks a setpoint stream by finite differences against the (unscaled) limits, the workspace
/// and the finger range. Returns a description of the first violation.
pub fn check_stream(config: &TrajectoryConfig, stream: &[Setpoint]) -> Result<(), String> {
    let dt = config.cycle_time;
    let limits = [
        config.linear,
        config.linear,
        config.linear,
        config.angular,
        config.angular,
        config.angular,
        config.finger,
        config.finger,
    ];
    for (k, sp) in stream.iter().enumerate() {
        if !config.workspace.contains(&sp.position, 1e-9) {
            return Err(format!(
                "cycle {k}: position {:?} outside workspace",
                sp.position
            ));
        }
        for f in sp.fingers {
            if f < config.finger_range.min - 1e-9 || f > config.finger_range.max + 1e-9 {
                return Err(format!("cycle {k}: finger {f} outside range"));
            }
        }
    }
    for order in 1..=3usize {
        for (k, w) in stream.windows(order + 1).enumerate() {
            let same_epoch = w.iter().all(|s| s.anchor_epoch == w[0].anchor_epoch);
            for (dof, lim) in limits.iter().enumerate() {
                if (3..6).contains(&dof) && !same_epoch {
                    continue;
                }
                let x: Vec<f64> = w.iter().map(|s| s.coordinates[dof]).collect();
                let d = match order {
                    1 => (x[1] - x[0]) / dt,
                    2 => (x[2] - 2.0 * x[1] + x[0]) / (dt * dt),
                    _ => (x[3] - 3.0 * x[2] + 3.0 * x[1] - x[0]) / (dt * dt * dt),
                };
                let limit = [lim.max_velocity, lim.max_acceleration, lim.max_jerk][order - 1];
                if d.abs() > limit * (1.0 + REL_TOL) + ABS_TOL[order - 1] {
                    return Err(format!(
                        "cycles {k}..{}: dof {dof} derivative {order} = {d} exceeds {limit}",
                        k + order
                    ));
                }
            }
        }
    }
    for (k, w) in stream.windows(2).enumerate() {
        // World angular speed from the emitted quaternions, across anchor changes too.
        let rot = quat(&w[1].orientation) * quat(&w[0].orientation).inverse();
        let speed = rot.angle() / dt;
        let bound = 3f64.sqrt() * config.angular.max_velocity;
        if speed > bound * (1.0 + REL_TOL) + ABS_TOL[0] {
            return Err(format!(
                "cycle {k}: angular speed {speed} > {bound}; coord vel {:?} -> {:?}, r {:?}, epochs {} {}",
                w[0].coordinate_velocity,
                w[1].coordinate_velocity,
                w[0].coordinates,
                w[0].anchor_epoch,
                w[1].anchor_epoch
            ));
        }
    }
    Ok(())
}
