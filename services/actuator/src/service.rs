//! `wheelchair-actuator run`: the loop on the pipeline's topics. Each period reads the wheel
//! commands and the encoders, takes over the boards once ([`crate::takeover`]), runs the wheel
//! loop and sends its voltages, and publishes `Odometry` and `MotorState`; on SIGTERM / SIGINT it
//! brakes to a standstill under closed loop, then sends 0 V (and the serial Stop frame).

use crate::boards::{Boards, SimBoards};
use crate::config::ActuatorConfig;
use crate::counters as c;
use crate::deadman::HoldReason;
use crate::serial::{DeviceOpener, Exchange, LinkCounters, SerialBoards};
use crate::takeover::{Step, TakeOver};
use crate::wheel_loop::WheelLoop;
use crate::Backend;
use anyhow::Context;
use shared_types::msg::ServiceState;
use shared_types::time::monotonic_ns;
use shared_types::{topics, MotorState, Odometry, WheelCommand};
use std::time::Duration;
use wheelchair_runtime::{Cycle, Flow, Publisher, Runtime, Subscriber, UsageError, Wake};

/// The service name (config section and runtime node).
pub const SERVICE: &str = "actuator";

/// Seconds to nanoseconds, as the loop's clock counts them.
fn s_ns(s: f64) -> u64 {
    (s * 1e9) as u64
}

/// The next due time of a publication of period `period` that was due at `due`, seen at `now`:
/// one period on, or one period from now when the loop fell behind (no burst of catch-up
/// publications).
pub fn next_due(due: u64, period: u64, now: u64) -> u64 {
    let next = due + period;
    if next <= now {
        now + period
    } else {
        next
    }
}

/// Whether the voltages of this period go to the boards: not while the link is down, and not in
/// the period of a reconnect (the boards hold 0 V after their Stop and the PIs restart from 0 V).
pub fn sends(ex: &Exchange) -> bool {
    !ex.down && !ex.reconnected
}

/// Whether the brakes are asked for with the voltages: during any hold (start-up, deadman, stop
/// request, shutdown) and with a latched wheel fault.
pub fn brakes(hold: Option<HoldReason>, fault: bool) -> bool {
    hold.is_some() || fault
}

/// What the `Health` text calls a hold of the set-point.
pub fn hold_label(hold: Option<HoldReason>) -> &'static str {
    match hold {
        None => "following",
        Some(HoldReason::StartUp) => "waiting for commands",
        Some(HoldReason::Silence) => "deadman",
        Some(HoldReason::StopRequested) => "stop",
        Some(HoldReason::Shutdown) => "shutdown",
    }
}

/// The actuator's `Health` (counters, errors, state, text; the crate doc lists them).
#[derive(Clone, Debug, PartialEq)]
pub struct HealthReport {
    /// `(slot, value)` of each counter ([`crate::counters`]).
    pub counters: [(usize, u64); 8],
    /// Rejected and foreign commands, link faults, encoder faults and a latched wheel fault.
    pub errors: u64,
    /// The boards are unreachable or a wheel fault is latched.
    pub degraded: bool,
    /// Fault, hold, link, voltages, "gaps R/B/I rc N foreign F".
    pub text: String,
}

impl HealthReport {
    /// The report of `lp` driving boards with link counters `l`, `down` while unreachable.
    pub fn of(lp: &WheelLoop, l: LinkCounters, down: bool) -> Self {
        let d = lp.deadman.counters;
        let g = lp.counters;
        let fault = lp.fault();
        let counters = [
            (c::COMMANDS_ACCEPTED, d.accepted),
            (c::COMMANDS_REJECTED, d.rejected),
            (c::DEADMAN_ACTIVATIONS, d.activations),
            (c::SETPOINTS_CLAMPED, d.clamped),
            (c::REPLY_TIMEOUTS, l.timeouts),
            (
                c::BAD_REPLIES,
                l.garbled + l.late + g.encoder_gaps + g.implausible_reads,
            ),
            (c::LINK_DOWNS, l.disconnects),
            (c::SPEED_HOLDS, g.speed_holds),
        ];
        let errors = d.rejected
            + d.foreign
            + l.timeouts
            + l.garbled
            + l.late
            + l.disconnects
            + g.encoder_gaps
            + g.implausible_reads
            + fault.is_some() as u64;
        let v = lp.volts();
        let text = format!(
            "{}{}; boards {}; {:+.1} V {:+.1} V; gaps {}/{}/{} rc {} foreign {}",
            fault.map_or(String::new(), |f| format!("{f}; ")),
            hold_label(lp.deadman.hold_reason()),
            if down { "DOWN" } else { "up" },
            v[0],
            v[1],
            g.encoder_gaps,
            g.gaps_bridged,
            g.implausible_reads,
            l.reconnects,
            d.foreign,
        );
        Self {
            counters,
            errors,
            degraded: down || fault.is_some(),
            text,
        }
    }

    /// Sets the report into `rt`'s Health.
    pub fn apply(&self, rt: &Runtime) {
        for (slot, value) in self.counters {
            rt.set_counter(slot, value);
        }
        rt.set_errors(self.errors);
        rt.set_state(if self.degraded {
            ServiceState::Degraded
        } else {
            ServiceState::Running
        });
        rt.set_text(&self.text);
    }
}

/// The loop with its boards and topics.
pub struct Service {
    lp: WheelLoop,
    boards: Boards,
    cmds: Subscriber<WheelCommand>,
    odom_pub: Publisher<Odometry>,
    state_pub: Publisher<MotorState>,
    /// The previous actuator's `MotorState` until the take-over.
    previous: Option<Subscriber<MotorState>>,
    takeover: TakeOver,
    next_odom_ns: u64,
    next_state_ns: u64,
    odom_period_ns: u64,
    state_period_ns: u64,
    reply_timeout_ns: u64,
    link_timeout_ns: u64,
    last_read_ns: u64,
    /// The latched wheel fault has been logged.
    fault_logged: bool,
}

impl Service {
    /// One loop period at `now_ns`.
    pub fn period(&mut self, now_ns: u64) -> anyhow::Result<()> {
        while let Some(cmd) = self.cmds.take()? {
            self.lp
                .on_command_from(&cmd, cmd.publisher_id(), cmd.received_ns);
        }
        let ex = self
            .boards
            .receive(now_ns, self.reply_timeout_ns, self.link_timeout_ns)?;
        if ex.reconnected && self.takeover.is_done() {
            self.lp.boards_restarted();
        }
        if let Some(s) = ex.sample {
            self.lp.on_encoders(s.counters, s.read_ns);
            self.last_read_ns = s.read_ns;
        }
        if !self.takeover.is_done() {
            if let Some(prev) = &self.previous {
                if let Some(m) = prev.latest()? {
                    let volts = [m.wheels[0].voltage, m.wheels[1].voltage];
                    self.takeover.on_previous_state(m.header().sent_ns, volts);
                }
            }
        }
        match self.takeover.step(now_ns, ex.down, self.lp.speed_ready()) {
            Step::Wait => {
                if !ex.down {
                    self.boards.request_encoders(now_ns);
                }
                return Ok(());
            }
            Step::Start(volts) => {
                self.lp.take_over(volts, now_ns);
                tracing::info!(
                    volts = ?volts, speeds = ?self.lp.odometry().wheel_speed, setpoint = ?self.lp.setpoint(),
                    "taking over the boards"
                );
                self.previous = None;
            }
            Step::Drive => {}
        }
        let volts = self.lp.control(now_ns);
        let fault = self.lp.fault();
        if let (Some(f), false) = (fault, self.fault_logged) {
            tracing::error!("{f}");
            self.fault_logged = true;
        }
        if sends(&ex) {
            let brake = brakes(self.lp.deadman.hold_reason(), fault.is_some());
            self.boards.send(volts, brake, now_ns)?;
        }
        self.publish(now_ns)
    }

    fn publish(&mut self, now_ns: u64) -> anyhow::Result<()> {
        let stamp = if self.last_read_ns != 0 {
            self.last_read_ns
        } else {
            now_ns
        };
        if now_ns >= self.next_odom_ns {
            self.next_odom_ns = next_due(self.next_odom_ns, self.odom_period_ns, now_ns);
            let lp = &self.lp;
            self.odom_pub
                .publish(None, stamp, |m| lp.fill_odometry(m))?;
        }
        if now_ns >= self.next_state_ns {
            self.next_state_ns = next_due(self.next_state_ns, self.state_period_ns, now_ns);
            let lp = &self.lp;
            self.state_pub
                .publish(None, stamp, |m| lp.fill_motor_state(m))?;
        }
        Ok(())
    }

    /// Sets the Health of `rt` from the loop and the link.
    pub fn report(&self, rt: &Runtime) {
        HealthReport::of(&self.lp, self.boards.counters(), self.boards.is_down()).apply(rt);
    }

    /// Logs set-point, speed, voltages and counters at debug level.
    pub fn log_status(&self) {
        tracing::debug!(
            setpoint = ?self.lp.setpoint(), speed = ?self.lp.odometry().wheel_speed,
            volts = ?self.lp.volts(), deadman = ?self.lp.deadman.counters, link = ?self.boards.counters(),
            "status"
        );
    }

    /// Shutdown: brakes under closed loop until the wheels stand still (at most `brake_s`), one
    /// loop `period` at a time, then 0 V and (serial) a Stop frame.
    pub fn brake_to_rest(&mut self, brake_s: f64, period: Duration) {
        let t0 = monotonic_ns();
        self.lp.shutdown(t0);
        self.takeover.skip();
        let deadline = t0 + s_ns(brake_s);
        let mut next = t0;
        loop {
            let now = monotonic_ns();
            if now >= deadline {
                break;
            }
            if let Err(e) = self.period(now) {
                tracing::warn!("while stopping: {e:#}");
                break;
            }
            if self.lp.volts() == [0.0; 2] && self.lp.deadman.at_rest() {
                break; // standing still
            }
            next += period.as_nanos() as u64;
            let now = monotonic_ns();
            if next > now {
                std::thread::sleep(Duration::from_nanos(next - now));
            }
        }
        self.boards.stop(monotonic_ns());
    }
}

/// Puts this (single-threaded) process under SCHED_FIFO at `priority`; logs and carries on if the
/// system refuses (no CAP_SYS_NICE).
fn set_realtime(priority: u8) {
    match crate::sched::fifo(priority) {
        Ok(()) => tracing::info!(priority, "SCHED_FIFO"),
        Err(e) => {
            tracing::warn!(priority, error = %e, "cannot use SCHED_FIFO; normal scheduling")
        }
    }
}

/// Runs the loop with a checked config on `backend` (default: `[actuator] backend`) until
/// SIGTERM / SIGINT, then brakes to a standstill and stops the boards.
pub fn run(cfg: &ActuatorConfig, backend: Option<Backend>) -> anyhow::Result<()> {
    let backend = match backend {
        Some(b) => b,
        None => cfg.backend.parse::<Backend>().map_err(UsageError)?,
    };
    let loop_cfg = cfg.loop_config().map_err(|e| UsageError(e.to_string()))?;
    let period = Duration::from_secs_f64(loop_cfg.gains.period_s);
    let rt = Runtime::new(SERVICE)?;
    if let Err(e) = crate::sched::tight_timers() {
        tracing::warn!(error = %e, "cannot set the timer slack; default wake-up slack");
    }
    if cfg.realtime_priority > 0 {
        set_realtime(cfg.realtime_priority);
    }
    // The previous actuator's last MotorState (history 1) before our own publisher exists.
    let previous = rt.subscriber(&topics::MOTOR_STATE)?;
    let cmds = rt.subscriber(&topics::WHEEL_COMMAND)?;
    let odom_pub = rt.publisher(&topics::ODOMETRY)?;
    let state_pub = rt.publisher(&topics::MOTOR_STATE)?;
    let boards = match &backend {
        Backend::Sim => Boards::Sim(Box::new(SimBoards::new(
            rt.publisher(&topics::MOTOR_DRIVE)?,
            rt.subscriber(&topics::ENCODER_TICKS)?,
        ))),
        Backend::Serial(dev) => {
            let mut s = cfg.serial.clone();
            if let Some(d) = dev {
                s.output_port = d.clone();
            }
            tracing::info!(port = %s.output_port, baud = s.baud, "serial motor boards");
            Boards::Serial(Box::new(SerialBoards::new(s.clone(), DeviceOpener::new(s))))
        }
    };
    tracing::info!(
        backend = %backend, kp = loop_cfg.gains.kp, ti_s = loop_cfg.gains.ti_s,
        period_ms = loop_cfg.gains.period_s * 1e3, "wheel loop"
    );
    let start = monotonic_ns();
    let period_ns = period.as_nanos() as u64;
    let mut svc = Service {
        lp: WheelLoop::new(loop_cfg),
        boards,
        cmds,
        odom_pub,
        state_pub,
        previous: Some(previous),
        takeover: TakeOver::new(start, cfg.speed_window_s, period_ns, cfg.takeover_max_age_s),
        next_odom_ns: start,
        next_state_ns: start,
        odom_period_ns: s_ns(1.0 / cfg.odometry_rate_hz),
        state_period_ns: s_ns(1.0 / cfg.motor_state_rate_hz),
        reply_timeout_ns: s_ns(cfg.serial.reply_timeout_s).max(3 * period_ns),
        link_timeout_ns: s_ns(cfg.serial.link_timeout_s),
        last_read_ns: 0,
        fault_logged: false,
    };
    let mut n = 0u64;
    let result = rt.run(Cycle::every(period), |wake| {
        if wake == Wake::Tick {
            svc.period(monotonic_ns())?;
            n += 1;
            if n.is_multiple_of(25) {
                svc.report(&rt);
            }
            if n.is_multiple_of(500) {
                svc.log_status();
            }
        }
        Ok(Flow::Continue)
    });
    // SIGTERM / SIGINT (or an error): brake under closed loop, then 0 V and a Stop frame.
    rt.set_state(ServiceState::Stopping);
    svc.brake_to_rest(cfg.shutdown_brake_s, period);
    svc.report(&rt);
    let _ = rt.publish_health();
    tracing::info!(
        speeds = ?svc.lp.odometry().wheel_speed, encoder = ?svc.lp.counters, link = ?svc.boards.counters(),
        "stopped"
    );
    result.context("actuator loop")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lp() -> WheelLoop {
        WheelLoop::new(ActuatorConfig::default().loop_config().unwrap())
    }

    #[test]
    fn publications_stay_on_their_grid_and_skip_when_behind() {
        assert_eq!(next_due(100, 20, 105), 120);
        assert_eq!(next_due(100, 20, 119), 120);
        // Fell behind by a period or more: next one a period from now, no burst.
        assert_eq!(next_due(100, 20, 120), 140);
        assert_eq!(next_due(100, 20, 175), 195);
    }

    #[test]
    fn nothing_is_sent_while_down_or_in_a_reconnect_period() {
        let mut ex = Exchange::default();
        assert!(sends(&ex));
        ex.down = true;
        assert!(!sends(&ex));
        ex.down = false;
        ex.reconnected = true;
        assert!(!sends(&ex));
    }

    #[test]
    fn every_hold_and_a_fault_brake() {
        assert!(!brakes(None, false));
        assert!(brakes(None, true));
        for h in [
            HoldReason::StartUp,
            HoldReason::Silence,
            HoldReason::StopRequested,
            HoldReason::Shutdown,
        ] {
            assert!(brakes(Some(h), false), "{h:?}");
        }
    }

    #[test]
    fn health_of_a_fresh_loop_waits_for_commands() {
        let h = HealthReport::of(&lp(), LinkCounters::default(), false);
        assert_eq!(
            h.text,
            "waiting for commands; boards up; +0.0 V +0.0 V; gaps 0/0/0 rc 0 foreign 0"
        );
        assert_eq!(h.errors, 0);
        assert!(!h.degraded);
        let slots: Vec<usize> = h.counters.iter().map(|(s, _)| *s).collect();
        assert_eq!(slots, (0..8).collect::<Vec<_>>());
    }

    #[test]
    fn link_faults_count_as_errors_and_a_down_link_degrades() {
        let l = LinkCounters {
            timeouts: 3,
            late: 1,
            garbled: 2,
            disconnects: 1,
            reconnects: 4,
            ..Default::default()
        };
        let h = HealthReport::of(&lp(), l, true);
        assert_eq!(h.errors, 7);
        assert!(h.degraded);
        assert!(h.text.contains("boards DOWN") && h.text.ends_with("rc 4 foreign 0"));
        assert_eq!(h.counters[c::REPLY_TIMEOUTS], (c::REPLY_TIMEOUTS, 3));
        assert_eq!(h.counters[c::BAD_REPLIES], (c::BAD_REPLIES, 3));
        assert_eq!(h.counters[c::LINK_DOWNS], (c::LINK_DOWNS, 1));
    }

    #[test]
    fn hold_labels() {
        assert_eq!(hold_label(None), "following");
        assert_eq!(hold_label(Some(HoldReason::Silence)), "deadman");
        assert_eq!(hold_label(Some(HoldReason::StopRequested)), "stop");
        assert_eq!(hold_label(Some(HoldReason::Shutdown)), "shutdown");
    }
}
