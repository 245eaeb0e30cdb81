//! The realtime loop: a [`Ticker`] on the `t0 + k · period` grid paces the cycles; each wake
//! polls the queues once, no WaitSet on this path (see the module docs of [`super`]).

use super::*;

/// Puts the calling thread on SCHED_FIFO at `priority` with a 1 ns timer slack.
pub(super) fn enter_realtime(priority: u8) {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: plain syscalls on the calling thread with a valid parameter struct.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        // SAFETY: as above; PR_SET_TIMERSLACK takes the slack in ns.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0u64, 0u64, 0u64) };
        info!(priority, "running on SCHED_FIFO");
    } else {
        warn!(
            priority,
            "cannot enter SCHED_FIFO ({}); running on the normal scheduler",
            std::io::Error::last_os_error()
        );
    }
}

impl Core {
    fn on_tick(&mut self, goals: &Subscriber<MotionGoalTopic>) {
        let wake = now_ns();
        let due = self.t0 + (self.k_last + 1) * self.period_ns;
        if wake < due {
            return;
        }
        let k_now = (wake - self.t0) / self.period_ns;
        let lateness = wake - due;
        self.jitter.saturating_record(lateness.max(1));
        if self.generator.is_none() {
            self.k_last = k_now;
            return;
        }
        let mut updates = k_now - self.k_last;
        let max_late_ns = self.settings.max_late_cycles as u64 * self.period_ns;
        if lateness > max_late_ns {
            self.report.deadline_misses += 1;
            self.monitor
                .missed(CYCLE_SUBJECT, Duration::from_nanos(max_late_ns));
            self.abort(BrakeReason::CycleOverrun);
            // Resume from the last setpoint: one update, the schedule restarts at this tick.
            updates = 1;
        }
        self.k_last = k_now;
        self.state_watchdog(wake);
        self.goal_stream_watchdog(wake, goals);

        self.resync_if_pending();
        let Some(generator) = &mut self.generator else {
            return;
        };
        let contact = self.state.in_contact != 0;
        let first = k_now + 1 - updates;
        let mut progress = generator.progress();
        if std::mem::take(&mut self.resynced_unpublished) {
            // At rest: nothing to catch up on.
            generator.current(&mut self.setpoint);
            updates = 1;
        } else {
            for k in first..=k_now {
                let now = (self.t0 + k * self.period_ns) as i128 - self.t0 as i128;
                progress = generator.update(
                    &CycleInput {
                        now: now as f64 * 1e-9,
                        contact,
                    },
                    &mut self.setpoint,
                );
            }
        }
        self.report.cycles += 1;
        self.report.catch_up_updates += updates - 1;

        let due_now = self.t0 + k_now * self.period_ns;
        self.publish_setpoint(due_now);
        self.end_cycle(&progress, wake);
        self.heartbeat_if_due(wake);
        self.compute
            .saturating_record(now_ns().saturating_sub(wake).max(1));
    }

    fn on_state(&mut self, subscriber: &Subscriber<RobotStateTopic>) {
        if let Some(sample) = subscriber.newest_valid(&mut self.monitor)
            && let Some(&state) = sample.payload().first()
        {
            let origin = sample.header().message.origin_stamp_ns;
            self.accept_state(state, origin);
        }
    }
}

pub(super) fn run(
    core: &mut Core,
    states: &Subscriber<RobotStateTopic>,
    goals: &Subscriber<MotionGoalTopic>,
    stop: Option<&AtomicBool>,
) -> Result<&'static str, NodeError> {
    // A timerfd on the `t0 + k · period` grid: WaitSet intervals have millisecond
    // granularity, which at 1 kHz means up to a period of jitter and merged ticks.
    let ticker = Ticker::starting_at(
        core.t0 + core.period_ns,
        Duration::from_nanos(core.period_ns),
    )?;
    Ok(loop {
        // The due times come from the grid; the expiration count only clears the readiness.
        if ticker.wait().is_none() {
            break "termination request";
        }
        if stop_requested(stop) {
            break "stop flag";
        }
        // The cycle first, then what arrived: a goal or a state change takes effect from the
        // setpoint just published (the order the tests' limit checks were validated with).
        core.on_tick(goals);
        core.on_state(states);
        core.on_goals(goals);
    })
}
