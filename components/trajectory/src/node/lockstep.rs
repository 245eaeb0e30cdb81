//! The lockstep loop: one cycle per new `robot/state`, settle and freeze (see the module docs
//! of [`super`]).

use super::*;

impl Core {
    /// One wake of the lockstep loop: the newest state, then the goals, the wall-clock
    /// watchdogs, and the state served (or the sim frozen on it).
    fn lockstep_wake(
        &mut self,
        states: &Subscriber<RobotStateTopic>,
        goals: &Subscriber<MotionGoalTopic>,
    ) -> Result<(), NodeError> {
        self.lockstep_on_state(states);
        self.on_goals(goals);
        let wake = now_ns();
        self.lockstep_state_watchdog(wake);
        self.goal_stream_watchdog(wake, goals);
        self.update_idle();
        if self.generator.is_some() && self.lockstep.pending && !self.lockstep.frozen {
            let t = self.state.driver_time_ns;
            let settle_ns = self.lockstep.settle_ns;
            if self
                .lockstep
                .idle_since_ns
                .is_some_and(|t_end| t >= t_end.saturating_add(settle_ns))
            {
                self.lockstep.frozen = true;
                info!(
                    driver_time_ns = t,
                    idle_since_ns = self.lockstep.idle_since_ns,
                    position = ?self.state.pose.position,
                    "lockstep: settled, freezing the driver until the next goal"
                );
                // The policy's cue that the scene is settled and stands still at `t`: its next
                // goal, or the frame it waits for, is then a function of driver time alone.
                let origin = self.state_origin_ns;
                self.publish_status(
                    self.lockstep.last_goal_id,
                    WireState::Idle,
                    MotionReason::None,
                    origin,
                );
            } else {
                self.lockstep_cycle(wake)?;
                self.update_idle();
            }
        }
        self.heartbeat_if_due(wake);
        Ok(())
    }

    /// Takes the newest `robot/state`; only one with a later driver time than the newest seen
    /// counts (the sim's idle heartbeat repeats its state).
    fn lockstep_on_state(&mut self, subscriber: &Subscriber<RobotStateTopic>) {
        let Some(sample) = subscriber.newest_valid(&mut self.monitor) else {
            return;
        };
        let Some(&state) = sample.payload().first() else {
            return;
        };
        let origin = sample.header().message.origin_stamp_ns;
        drop(sample);
        let t = state.driver_time_ns;
        let first = self.generator.is_none() && self.lockstep.served_ns.is_none();
        let newer = first || t > self.state.driver_time_ns;
        // A driver that restarted (its clock starts over) is only taken once the old one was
        // declared lost; before that an older time is a stale message.
        let restarted = self.state_lost && t < self.state.driver_time_ns;
        if !(newer || restarted) {
            return;
        }
        if restarted {
            info!(
                driver_time_ns = t,
                "lockstep: driver time went back, driver restarted"
            );
            self.lockstep.served_ns = None;
        }
        self.lockstep.pending = true;
        self.lockstep.awaiting_since_ns = None;
        self.accept_state(state, origin);
    }

    /// A setpoint went unanswered for `robot_state_timeout_ms`: the driver stopped stepping.
    fn lockstep_state_watchdog(&mut self, wake: u64) {
        let timeout_ns = (self.settings.robot_state_timeout_ms * 1e6) as u64;
        if let Some(sent) = self.lockstep.awaiting_since_ns
            && !self.state_lost
            && wake.saturating_sub(sent) > timeout_ns
        {
            self.state_lost = true;
            self.lockstep.awaiting_since_ns = None;
            warn!(
                timeout_ms = self.settings.robot_state_timeout_ms,
                "robot/state lost: the driver did not answer the last setpoint"
            );
            self.abort(BrakeReason::RobotStateLost);
        }
    }

    /// Tracks `T_end`: the driver time of the cycle the node became idle (no goal, at rest).
    fn update_idle(&mut self) {
        let idle = self.running.is_none() && self.generator.as_ref().is_some_and(at_rest);
        if !idle {
            self.lockstep.idle_since_ns = None;
        } else if self.lockstep.idle_since_ns.is_none() {
            self.lockstep.idle_since_ns = Some(self.state.driver_time_ns);
        }
    }

    /// Serves the newest state: one generator update, one setpoint.
    fn lockstep_cycle(&mut self, wake: u64) -> Result<(), NodeError> {
        let t = self.state.driver_time_ns;
        if let Some(previous) = self.lockstep.served_ns {
            // The sim steps only on this node's setpoints, so the state after a served one is
            // exactly one setpoint's worth of physics later.
            let measured_ns = t.saturating_sub(previous);
            let expected = self.period_ns as f64;
            if (measured_ns as f64 - expected).abs() > LOCKSTEP_PERIOD_TOLERANCE * expected {
                let measured_ms = measured_ns as f64 * 1e-6;
                let err = NodeError::LockstepPeriod {
                    control_rate_hz: self.control_rate_hz,
                    measured_ms,
                    measured_hz: 1e3 / measured_ms,
                    expected_ms: expected * 1e-6,
                };
                error!(
                    control_rate_hz = self.control_rate_hz,
                    measured_period_ms = measured_ms,
                    "{err}"
                );
                self.monitor
                    .missed(LOCKSTEP_SUBJECT, Duration::from_nanos(self.period_ns));
                return Err(err);
            }
        }
        self.lockstep.served_ns = Some(t);
        self.lockstep.pending = false;
        self.resync_if_pending();
        let Some(generator) = &mut self.generator else {
            return Ok(());
        };
        let input = CycleInput {
            // The goal stamps and deadlines the generator compares this with are wall times;
            // its motion advances by the cycle time per update whatever the clock says.
            now: (wake as i128 - self.t0 as i128) as f64 * 1e-9,
            contact: self.state.in_contact != 0,
        };
        let progress = if std::mem::take(&mut self.resynced_unpublished) {
            generator.current(&mut self.setpoint);
            generator.progress()
        } else {
            generator.update(&input, &mut self.setpoint)
        };
        self.report.cycles += 1;
        self.publish_setpoint(self.state_origin_ns);
        self.lockstep.awaiting_since_ns = Some(now_ns());
        self.end_cycle(&progress, t);
        self.compute
            .saturating_record(now_ns().saturating_sub(wake).max(1));
        Ok(())
    }
}

pub(super) fn run(
    core: &mut Core,
    states: &Subscriber<RobotStateTopic>,
    goals: &Subscriber<MotionGoalTopic>,
    stop: Option<&AtomicBool>,
) -> Result<&'static str, NodeError> {
    // Every wake drains both queues (`lockstep_wake`): which one fired does not matter.
    let events = EventLoop::new()?;
    let _on_state = events.on_message(states)?;
    let _on_goal = events.on_message(goals)?;
    // The watchdogs run on the wall clock, also while no message arrives.
    let s = &core.settings;
    let watchdog_ms = s
        .goal_stream_check_ms
        .min(s.robot_state_timeout_ms / 4.0)
        .min(s.heartbeat_period_s * 1e3);
    let timeout = Duration::from_secs_f64((watchdog_ms * 1e-3).max(1e-4));
    loop {
        // The callback only wakes the loop: the queues are drained below, which also consumes
        // the wake-ups.
        // A signal that only cut the wait short (SIGCONT after a SIGSTOP) is no reason to stop.
        if events.wait_once(timeout)? == Waited::TerminationRequest {
            return Ok("termination request");
        }
        if stop_requested(stop) {
            return Ok("stop flag");
        }
        core.lockstep_wake(states, goals)?;
    }
}
