//! The deadman and set-point guard: what wheel speeds the PI loops are allowed to chase.
//!
//! Rules (DESIGN.md, safety stance):
//! * at start-up the set-point is zero until the first valid [`WheelCommand`];
//! * a command with a NaN or infinite speed is rejected and counted, and does not feed the deadman;
//! * valid speeds are clamped to `±max_wheel_speed_rad_s` (clamps are counted);
//! * `WheelCommand.stop = 1` ramps to zero like the deadman (it is a valid command: it feeds the
//!   deadman, so a controller that holds the chair with `stop` is not reported as silent);
//! * no valid command for `timeout_s` (100 ms by default: five periods of the 50 Hz controller,
//!   half of DESIGN.md's 200 ms bound) ramps to zero (a deadman activation is counted once per
//!   silence) until the next valid command;
//! * [`Deadman::shutdown`] ramps to zero for good;
//! * **one commander**: drive commands are followed from one publisher only, the one whose
//!   valid commands keep coming (another takes over only after the first fell silent for
//!   `timeout_s`, and not one that was sending drive commands meanwhile: a leftover jog does
//!   not inherit the chair when the controller dies); a second publisher's drive commands are
//!   ignored and counted
//!   ([`DeadmanCounters::foreign`]), and do not feed the deadman. A stop from anyone is
//!   followed, and a stop from another publisher than the commander (the supervisor, a
//!   leftover jog) holds the chair for [`FOREIGN_STOP_HOLD_S`] whatever the commander sends; a
//!   stop never makes its sender the commander (the supervisor stopping the wheels while the
//!   controller restarts must not lock the restarted controller out).
//!
//! Ramps are linear in time from the set-point held when the stop began to zero over `ramp_s`,
//! so the stop always completes within `ramp_s` whatever the speed. The motors' ±12 V and the
//! chair's inertia limit the real deceleration; the ramp only keeps the set-point from stepping.

use serde::{Deserialize, Serialize};
use shared_types::msg::WheelCommand;

/// How long a stop from another publisher than the commander holds the chair, s: the
/// commander's next drive command does not undo it.
pub const FOREIGN_STOP_HOLD_S: f64 = 1.0;

/// Second publishers remembered at once (a topic allows 4 publishers).
const MAX_FOREIGN_TRACKED: usize = 8;

/// Settings of the deadman (part of `[actuator]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DeadmanConfig {
    /// Silence after the last valid command that triggers the stop, s. Default 0.1 (five periods
    /// of the 50 Hz controller; DESIGN.md allows at most 0.2). With the brakes and −12 V stopping
    /// the chair at about 2 m/s², a chair at 0.16 m/s is at rest 0.18 s after its commander dies.
    pub timeout_s: f64,
    /// Duration of the linear ramp of the set-point to zero, s. Default 0.03.
    pub ramp_s: f64,
    /// Set-point limit, |rad/s| per wheel. Default 10 (1.6 m/s with 0.16 m wheels).
    pub max_wheel_speed_rad_s: f64,
    /// Largest rate of change of a followed set-point, rad/s² (0 = unlimited). Default 5
    /// (0.8 m/s² at the rim: above what the 12 V motors give the loaded chair, so it only removes
    /// voltage steps, e.g. when a restarted actuator takes over a moving chair).
    pub max_accel_rad_s2: f64,
}

impl Default for DeadmanConfig {
    fn default() -> Self {
        Self {
            timeout_s: 0.1,
            ramp_s: 0.03,
            max_wheel_speed_rad_s: 10.0,
            max_accel_rad_s2: 5.0,
        }
    }
}

/// Why the set-point is being held at (or ramped to) zero.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HoldReason {
    /// No valid command since start-up.
    StartUp,
    /// No valid command for `timeout_s`.
    Silence,
    /// The latest command asked to stop.
    StopRequested,
    /// The actuator is shutting down.
    Shutdown,
}

/// What [`Deadman::on_command`] did with a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandVerdict {
    /// Accepted as sent.
    Accepted,
    /// Accepted with at least one wheel clamped to the limit.
    Clamped,
    /// Accepted as a stop request.
    Stop,
    /// Rejected: a speed was NaN or infinite.
    Rejected,
    /// Ignored: a drive command from a second publisher while the commander is live.
    Foreign,
    /// The commander's drive command, not followed: another publisher's stop holds.
    Held,
    /// Ignored: the actuator is shutting down.
    Ignored,
}

/// Counters for the actuator's Health message.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DeadmanCounters {
    /// Valid commands accepted (incl. clamped and stop).
    pub accepted: u64,
    /// Commands rejected for a NaN or infinite speed.
    pub rejected: u64,
    /// Commands with at least one wheel clamped.
    pub clamped: u64,
    /// Times the deadman fired (one per silence, not per cycle).
    pub activations: u64,
    /// Drive commands ignored because they came from a second publisher.
    pub foreign: u64,
}

/// The guard. Feed it commands with [`Deadman::on_command`] and ask for the set-point once per loop
/// period with [`Deadman::setpoint`]; both take the caller's clock (ns), so tests run on virtual time.
#[derive(Clone, Debug)]
pub struct Deadman {
    cfg: DeadmanConfig,
    /// Latest valid target `[left, right]`, rad/s (already clamped).
    target: [f64; 2],
    last_valid_ns: Option<u64>,
    hold: Option<HoldReason>,
    /// Ramp start: time and set-point when the current hold began.
    ramp_from: Option<(u64, [f64; 2])>,
    /// The set-point returned last, and when.
    last: [f64; 2],
    last_ns: Option<u64>,
    /// The commander (publisher id) and when its latest valid command came.
    owner: Option<(u128, u64)>,
    /// Drive commands are not followed before this: another publisher's stop holds.
    foreign_stop_until_ns: u64,
    /// Publishers whose drive commands were ignored within the last `timeout_s`, and when.
    foreign_seen: Vec<(u128, u64)>,
    /// Counters.
    pub counters: DeadmanCounters,
}

impl Deadman {
    /// A guard holding zero (start-up).
    pub fn new(cfg: DeadmanConfig) -> Self {
        Self {
            cfg,
            target: [0.0; 2],
            last_valid_ns: None,
            hold: Some(HoldReason::StartUp),
            ramp_from: None,
            last: [0.0; 2],
            last_ns: None,
            owner: None,
            foreign_stop_until_ns: 0,
            foreign_seen: Vec::with_capacity(MAX_FOREIGN_TRACKED),
            counters: DeadmanCounters::default(),
        }
    }

    /// Its settings.
    pub fn config(&self) -> &DeadmanConfig {
        &self.cfg
    }

    /// Takes one wheel command received at `now_ns` from the one publisher there is (see
    /// [`Deadman::on_command_from`]).
    pub fn on_command(&mut self, cmd: &WheelCommand, now_ns: u64) -> CommandVerdict {
        self.on_command_from(cmd, 0, now_ns)
    }

    /// Takes one wheel command received at `now_ns` from publisher `source` (see the module
    /// documentation: one commander, a stop from anyone).
    pub fn on_command_from(
        &mut self,
        cmd: &WheelCommand,
        source: u128,
        now_ns: u64,
    ) -> CommandVerdict {
        if self.hold == Some(HoldReason::Shutdown) {
            return CommandVerdict::Ignored;
        }
        if !cmd.omega.iter().all(|w| w.is_finite()) {
            self.counters.rejected += 1;
            return CommandVerdict::Rejected;
        }
        let timeout_ns = (self.cfg.timeout_s * 1e9) as u64;
        self.foreign_seen
            .retain(|&(_, t)| now_ns.saturating_sub(t) < timeout_ns);
        let commander = match self.owner {
            Some((id, t)) if now_ns.saturating_sub(t) < timeout_ns => id == source,
            // No live commander: this publisher becomes it, unless it was sending drive
            // commands while another commanded (a leftover jog must not inherit the chair
            // when the controller dies; it may only after falling silent itself).
            _ => !self.foreign_seen.iter().any(|&(id, _)| id == source),
        };
        if cmd.stop != 0 {
            self.counters.accepted += 1;
            self.last_valid_ns = Some(now_ns);
            // A stop never makes its sender the commander (the supervisor stopping the wheels
            // while the controller restarts must not lock the restarted controller out). From
            // the commander it refreshes it; from another publisher while a commander drives
            // it holds over the commander; with no live commander it is just a stop.
            let live = self
                .owner
                .filter(|&(_, t)| now_ns.saturating_sub(t) < timeout_ns);
            match live {
                Some((id, _)) if id == source => self.owner = Some((source, now_ns)),
                Some(_) => {
                    self.foreign_stop_until_ns =
                        now_ns.saturating_add((FOREIGN_STOP_HOLD_S * 1e9) as u64)
                }
                None => {}
            }
            self.begin_hold(HoldReason::StopRequested, now_ns);
            self.target = [0.0; 2];
            return CommandVerdict::Stop;
        }
        if !commander {
            self.counters.foreign += 1;
            self.foreign_seen.retain(|&(id, _)| id != source);
            if self.foreign_seen.len() < MAX_FOREIGN_TRACKED {
                self.foreign_seen.push((source, now_ns));
            }
            return CommandVerdict::Foreign;
        }
        self.counters.accepted += 1;
        self.last_valid_ns = Some(now_ns);
        self.owner = Some((source, now_ns));
        if now_ns < self.foreign_stop_until_ns {
            // The commander is alive (it feeds the deadman) but another's stop holds.
            self.begin_hold(HoldReason::StopRequested, now_ns);
            self.target = [0.0; 2];
            return CommandVerdict::Held;
        }
        let lim = self.cfg.max_wheel_speed_rad_s;
        let clamped = cmd.omega.map(|w| w.clamp(-lim, lim));
        self.target = clamped;
        self.hold = None;
        self.ramp_from = None;
        if clamped != cmd.omega {
            self.counters.clamped += 1;
            CommandVerdict::Clamped
        } else {
            CommandVerdict::Accepted
        }
    }

    fn begin_hold(&mut self, why: HoldReason, now_ns: u64) {
        if self.ramp_from.is_none() {
            self.ramp_from = Some((now_ns, self.last));
        }
        self.hold = Some(why);
    }

    /// The set-point `[left, right]`, rad/s, at `now_ns`: the latest valid command, or a ramp to zero
    /// while held. Call once per loop period (it also detects the deadman silence).
    pub fn setpoint(&mut self, now_ns: u64) -> [f64; 2] {
        if self.hold.is_none() {
            let silent = match self.last_valid_ns {
                Some(t) => now_ns.saturating_sub(t) as f64 * 1e-9 >= self.cfg.timeout_s,
                None => true,
            };
            if silent {
                self.counters.activations += 1;
                self.begin_hold(HoldReason::Silence, now_ns);
            }
        }
        let dt = self
            .last_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9);
        self.last_ns = Some(now_ns);
        self.last = match (self.hold, self.ramp_from) {
            (None, _) if self.cfg.max_accel_rad_s2 > 0.0 => {
                let step = self.cfg.max_accel_rad_s2 * dt;
                let mut out = self.last;
                for (o, t) in out.iter_mut().zip(self.target) {
                    *o += (t - *o).clamp(-step, step);
                }
                out
            }
            (None, _) => self.target,
            (Some(_), None) => [0.0; 2],
            (Some(_), Some((t0, from))) => {
                let elapsed = now_ns.saturating_sub(t0) as f64 * 1e-9;
                let k = if self.cfg.ramp_s > 0.0 {
                    (1.0 - elapsed / self.cfg.ramp_s).max(0.0)
                } else {
                    0.0
                };
                from.map(|w| w * k)
            }
        };
        self.last
    }

    /// Take-over of a chair already rolling at `speeds` (rad/s), e.g. after the previous actuator
    /// died: the set-point starts at the measured speeds, as if they had been commanded at
    /// `now_ns`, so the set-point does not step; the next command is slewed to from there, and if
    /// none comes within `timeout_s` the deadman ramps to zero as usual. Wheels at rest (or a
    /// non-finite speed) keep the start-up hold: zero until the first command.
    pub fn take_over(&mut self, speeds: [f64; 2], now_ns: u64) {
        if !speeds.iter().all(|w| w.is_finite()) || speeds == [0.0; 2] {
            return;
        }
        let lim = self.cfg.max_wheel_speed_rad_s;
        let s = speeds.map(|w| w.clamp(-lim, lim));
        match self.hold {
            // A command already arrived: it stays the target, slewed to from the measured speed.
            None => {}
            Some(HoldReason::StartUp) => {
                self.target = s;
                self.last_valid_ns = Some(now_ns);
                self.hold = None;
                self.ramp_from = None;
            }
            // Stop, silence or shutdown: ramp to zero from the measured speed.
            Some(_) => self.ramp_from = Some((now_ns, s)),
        }
        self.last = s;
        self.last_ns = Some(now_ns);
    }

    /// Starts the final ramp to zero; commands are ignored from now on.
    pub fn shutdown(&mut self, now_ns: u64) {
        self.begin_hold(HoldReason::Shutdown, now_ns);
    }

    /// Why the set-point is held, or `None` while following commands.
    pub fn hold_reason(&self) -> Option<HoldReason> {
        self.hold
    }

    /// True while the guard holds or ramps the set-point to zero for lack of commands (start-up or
    /// silence), the `MotorState.deadman` flag.
    pub fn deadman_active(&self) -> bool {
        matches!(self.hold, Some(HoldReason::StartUp | HoldReason::Silence))
    }

    /// True once a hold's ramp has reached zero (or none is under way).
    pub fn at_rest(&self) -> bool {
        self.last == [0.0; 2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// Settings with the slew limit off, so tests see commanded values at once.
    fn instant() -> DeadmanConfig {
        DeadmanConfig {
            max_accel_rad_s2: 0.0,
            ..Default::default()
        }
    }

    fn cmd(l: f64, r: f64) -> WheelCommand {
        WheelCommand {
            omega: [l, r],
            ..Default::default()
        }
    }

    #[test]
    fn one_commander_is_followed_and_a_stop_from_anyone_holds() {
        let mut d = Deadman::new(instant());
        let (controller, jog, supervisor, restarted) = (7u128, 8u128, 9u128, 10u128);
        let stop = WheelCommand {
            stop: 1,
            ..cmd(0.0, 0.0)
        };
        // The controller drives; a leftover jog's drive commands are ignored and counted.
        let v = d.on_command_from(&cmd(2.0, 2.0), controller, 0);
        assert_eq!(v, CommandVerdict::Accepted);
        let v = d.on_command_from(&cmd(9.0, -9.0), jog, 5 * MS);
        assert_eq!(v, CommandVerdict::Foreign);
        assert_eq!(d.setpoint(10 * MS), [2.0, 2.0]);
        assert_eq!(d.counters.foreign, 1);
        // The controller dies at 0 ms; the jog that keeps sending neither feeds the deadman
        // nor inherits the chair.
        for k in 1..10u64 {
            let v = d.on_command_from(&cmd(9.0, -9.0), jog, 20 * k * MS);
            assert_eq!(v, CommandVerdict::Foreign, "at {} ms", 20 * k);
        }
        d.setpoint(200 * MS); // the silence is noticed, the ramp (ramp_s) begins
        d.setpoint(200 * MS + (d.config().ramp_s * 1e9) as u64);
        assert!(
            d.at_rest(),
            "the jog drove the chair after the controller died"
        );
        assert_eq!(d.hold_reason(), Some(HoldReason::Silence));
        // A restarted controller (a new publisher) takes over; the jog stays ignored.
        let v = d.on_command_from(&cmd(1.0, 1.0), restarted, 215 * MS);
        assert_eq!(v, CommandVerdict::Accepted);
        let v = d.on_command_from(&cmd(2.0, 2.0), jog, 220 * MS);
        assert_eq!(v, CommandVerdict::Foreign);
        // A stop from another publisher wins for FOREIGN_STOP_HOLD_S over the commander.
        let v = d.on_command_from(&stop, supervisor, 230 * MS);
        assert_eq!(v, CommandVerdict::Stop);
        let hold_ns = (FOREIGN_STOP_HOLD_S * 1e9) as u64;
        let mut t = 240 * MS;
        while t < 230 * MS + hold_ns {
            let v = d.on_command_from(&cmd(1.0, 1.0), restarted, t);
            assert_eq!(v, CommandVerdict::Held, "at {} ms", t / MS);
            t += 20 * MS;
        }
        d.setpoint(t);
        assert!(d.at_rest(), "held at rest through the foreign stop");
        assert_eq!(
            d.hold_reason(),
            Some(HoldReason::StopRequested),
            "and not silent"
        );
        let v = d.on_command_from(&cmd(1.0, 1.0), restarted, t + 20 * MS);
        assert_eq!(v, CommandVerdict::Accepted);
        assert_eq!(d.setpoint(t + 30 * MS), [1.0, 1.0]);
        // The controller dies; the supervisor stops the wheels until the restarted one runs
        // (every 50 ms). With no live commander those stops neither hold nor make the
        // supervisor the commander: the restarted controller, whose first command comes right
        // after the supervisor's last stop, is followed.
        let (sup_t, new_ctl) = (t + 2_000 * MS, 11u128);
        for k in 0..4u64 {
            let v = d.on_command_from(&stop, supervisor, sup_t + 50 * k * MS);
            assert_eq!(v, CommandVerdict::Stop);
        }
        let u = sup_t + 160 * MS;
        let v = d.on_command_from(&cmd(1.0, 1.0), new_ctl, u);
        assert_eq!(
            v,
            CommandVerdict::Accepted,
            "the restarted controller was locked out"
        );
        let t = u;
        // The commander's own stop lasts only until its next drive command.
        let v = d.on_command_from(&stop, new_ctl, t + 40 * MS);
        assert_eq!(v, CommandVerdict::Stop);
        let v = d.on_command_from(&cmd(1.0, 1.0), new_ctl, t + 60 * MS);
        assert_eq!(v, CommandVerdict::Accepted);
    }

    #[test]
    fn zero_at_start_up_until_the_first_command() {
        let mut d = Deadman::new(instant());
        for k in 0..100 {
            assert_eq!(d.setpoint(k * 2 * MS), [0.0; 2]);
        }
        assert_eq!(d.hold_reason(), Some(HoldReason::StartUp));
        assert!(d.deadman_active());
        assert_eq!(
            d.counters.activations, 0,
            "start-up hold is not a deadman activation"
        );
        assert_eq!(
            d.on_command(&cmd(1.0, 2.0), 200 * MS),
            CommandVerdict::Accepted
        );
        assert_eq!(d.setpoint(202 * MS), [1.0, 2.0]);
        assert!(!d.deadman_active());
    }

    #[test]
    fn silence_of_100ms_ramps_to_zero_within_the_ramp_time() {
        let mut d = Deadman::new(instant());
        d.on_command(&cmd(4.0, -4.0), 0);
        // Still following 1 ms before the timeout.
        assert_eq!(d.setpoint(99 * MS), [4.0, -4.0]);
        // Fires at 100 ms; the ramp is linear over 30 ms.
        assert_eq!(d.setpoint(100 * MS), [4.0, -4.0]);
        assert_eq!(d.counters.activations, 1);
        assert!(d.deadman_active());
        let mid = d.setpoint(115 * MS);
        assert!(
            (mid[0] - 2.0).abs() < 1e-9 && (mid[1] + 2.0).abs() < 1e-9,
            "{mid:?}"
        );
        assert_eq!(d.setpoint(130 * MS), [0.0; 2]);
        assert_eq!(d.setpoint(400 * MS), [0.0; 2]);
        assert_eq!(d.counters.activations, 1, "one activation per silence");
        assert!(d.at_rest());
        // A new command resumes at once.
        d.on_command(&cmd(1.0, 1.0), 401 * MS);
        assert_eq!(d.setpoint(402 * MS), [1.0, 1.0]);
    }

    #[test]
    fn non_finite_commands_are_rejected_counted_and_do_not_feed_the_deadman() {
        let mut d = Deadman::new(instant());
        d.on_command(&cmd(1.0, 1.0), 0);
        for (k, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
            .into_iter()
            .enumerate()
        {
            let t = (25 + 25 * k as u64) * MS;
            assert_eq!(d.on_command(&cmd(bad, 1.0), t), CommandVerdict::Rejected);
            assert_eq!(
                d.setpoint(t),
                [1.0, 1.0],
                "a rejected command keeps the previous target"
            );
        }
        assert_eq!(d.counters.rejected, 3);
        d.setpoint(100 * MS);
        assert_eq!(
            d.counters.activations, 1,
            "rejected commands must not keep the chair alive"
        );
    }

    #[test]
    fn setpoints_are_clamped_to_the_limit() {
        let mut d = Deadman::new(DeadmanConfig {
            max_wheel_speed_rad_s: 5.0,
            ..instant()
        });
        assert_eq!(d.on_command(&cmd(7.0, -9.0), 0), CommandVerdict::Clamped);
        assert_eq!(d.setpoint(MS), [5.0, -5.0]);
        assert_eq!(d.counters.clamped, 1);
    }

    #[test]
    fn stop_flag_ramps_to_zero_and_feeds_the_deadman() {
        let mut d = Deadman::new(instant());
        d.on_command(&cmd(3.0, 3.0), 0);
        d.setpoint(MS);
        let stop = WheelCommand {
            omega: [3.0, 3.0],
            stop: 1,
            ..Default::default()
        };
        assert_eq!(d.on_command(&stop, 10 * MS), CommandVerdict::Stop);
        assert_eq!(d.setpoint(10 * MS), [3.0, 3.0]);
        assert_eq!(d.setpoint(40 * MS), [0.0; 2]);
        assert_eq!(d.hold_reason(), Some(HoldReason::StopRequested));
        // Stop commands keep arriving: no deadman activation.
        for k in 1..20 {
            d.on_command(&stop, (10 + 20 * k) * MS);
            d.setpoint((10 + 20 * k) * MS);
        }
        assert_eq!(d.counters.activations, 0);
        assert!(!d.deadman_active());
    }

    #[test]
    fn shutdown_ramps_to_zero_and_ignores_later_commands() {
        let mut d = Deadman::new(instant());
        d.on_command(&cmd(2.0, 2.0), 0);
        d.setpoint(MS);
        d.shutdown(2 * MS);
        assert_eq!(
            d.on_command(&cmd(5.0, 5.0), 3 * MS),
            CommandVerdict::Ignored
        );
        assert_eq!(d.setpoint(32 * MS), [0.0; 2]);
        assert_eq!(d.hold_reason(), Some(HoldReason::Shutdown));
    }

    #[test]
    fn a_stop_during_a_ramp_does_not_restart_it_from_the_old_speed() {
        let mut d = Deadman::new(instant());
        d.on_command(&cmd(4.0, 4.0), 0);
        d.setpoint(100 * MS); // deadman fires, ramp from 4
        let mid = d.setpoint(115 * MS);
        d.shutdown(115 * MS);
        let after = d.setpoint(116 * MS);
        assert!(after[0] <= mid[0], "{after:?} vs {mid:?}");
    }

    #[test]
    fn followed_setpoints_are_slew_limited() {
        // 5 rad/s² and 2 ms periods: 0.01 rad/s per period; 1 rad/s is reached after 100 periods.
        let mut d = Deadman::new(DeadmanConfig::default());
        d.setpoint(0);
        d.on_command(&cmd(1.0, -1.0), 0);
        let first = d.setpoint(2 * MS);
        assert!(
            (first[0] - 0.01).abs() < 1e-12 && (first[1] + 0.01).abs() < 1e-12,
            "{first:?}"
        );
        let mut sp = first;
        for k in 2..=100 {
            d.on_command(&cmd(1.0, -1.0), k * 2 * MS);
            sp = d.setpoint(k * 2 * MS);
        }
        assert!((sp[0] - 1.0).abs() < 1e-9, "{sp:?}");
    }

    #[test]
    fn take_over_starts_from_the_measured_speed_and_still_times_out() {
        let mut d = Deadman::new(DeadmanConfig::default());
        d.take_over([1.5, 1.4], 0);
        assert_eq!(d.setpoint(2 * MS), [1.5, 1.4]);
        assert!(!d.deadman_active());
        // No command follows: the deadman fires 100 ms after the take-over and ramps to zero.
        d.setpoint(100 * MS);
        assert_eq!(d.counters.activations, 1);
        assert_eq!(d.setpoint(131 * MS), [0.0; 2]);
        // A chair at rest keeps the start-up hold.
        let mut d = Deadman::new(DeadmanConfig::default());
        d.take_over([0.0, 0.0], 0);
        assert_eq!(d.hold_reason(), Some(HoldReason::StartUp));
        // A command that came before the take-over is slewed to from the measured speed, not
        // from zero (5 rad/s² × 2 ms = 0.01 rad/s per period).
        let mut d = Deadman::new(DeadmanConfig::default());
        d.on_command(&cmd(1.0, 1.0), 0);
        d.take_over([0.8, 0.8], MS);
        let sp = d.setpoint(3 * MS);
        assert!((sp[0] - 0.81).abs() < 1e-9, "{sp:?}");
    }
}
