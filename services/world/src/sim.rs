//! The simulated world on a caller-supplied clock: the plant integrated in fixed substeps up to
//! "now", the motor boards, the judge, and which outputs are due. `main.rs` feeds it monotonic
//! time and MotorDrive commands and publishes what [`World::advance_to`] returns.

use shared_types::map::GridMap;
use shared_types::{RunVerdict, TruthPose};
use wheelchair_model::plant::Plant;

use crate::boards::MotorBoards;
use crate::config::WorldConfig;
use crate::judge::{Judge, TrajectorySample};

/// The true state at one instant (what TruthPose carries).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Monotonic time of this state, ns.
    pub stamp_ns: u64,
    /// Axle-centre x, m.
    pub x: f64,
    /// Axle-centre y, m.
    pub y: f64,
    /// Heading, rad, wrapped to (−π, π].
    pub theta: f64,
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
    /// Wheel rotation rates `[left, right]`, rad/s.
    pub wheel_speed: [f64; 2],
}

/// The running verdict (what RunVerdict carries).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Monotonic time, ns.
    pub stamp_ns: u64,
    /// Simulated time integrated so far, s.
    pub sim_time_s: f64,
    /// Distance travelled by the axle centre, m.
    pub distance_m: f64,
    /// Smallest footprint clearance so far, m (+∞ in an empty world).
    pub min_clearance_m: f64,
    /// Distinct contacts so far.
    pub collisions: u32,
    /// Whether the footprint touches an occupied cell now.
    pub in_collision: bool,
}

impl Truth {
    /// Fills a TruthPose message with this state (the header is the publisher's).
    pub fn write_to(&self, m: &mut TruthPose) {
        m.x = self.x;
        m.y = self.y;
        m.theta = self.theta;
        m.v = self.v;
        m.omega = self.omega;
        m.wheel_speed = self.wheel_speed;
    }
}

impl Verdict {
    /// Fills a RunVerdict message with this verdict (the header is the publisher's).
    pub fn write_to(&self, m: &mut RunVerdict) {
        m.sim_time_s = self.sim_time_s;
        m.distance_m = self.distance_m;
        m.min_clearance_m = self.min_clearance_m;
        m.collisions = self.collisions;
        m.in_collision = self.in_collision as u8;
        m._pad = [0; 3];
    }
}

/// Outputs due after an [`World::advance_to`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Due {
    /// Encoder counters `[left, right]` and their read time, ns.
    pub encoder: Option<([u8; 2], u64)>,
    /// The true pose.
    pub truth: Option<Truth>,
    /// The verdict.
    pub verdict: Option<Verdict>,
}

/// Counters reported in the world's Health (see the crate doc for the slot numbers).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WorldCounters {
    /// Drive commands accepted.
    pub drive_commands: u64,
    /// Drive commands rejected (non-finite).
    pub drive_rejected: u64,
    /// Board watchdog trips.
    pub watchdog_trips: u64,
    /// EncoderTicks due (published).
    pub encoder_reads: u64,
    /// TruthPose due (published).
    pub truth_poses: u64,
    /// Physics substeps integrated.
    pub substeps: u64,
    /// Collisions so far.
    pub collisions: u64,
    /// Times the loop was more than `max_lag_s` behind and skipped the gap.
    pub lag_skips: u64,
}

impl WorldCounters {
    /// `Health::counters` in slot order (see the crate doc).
    pub fn health(&self) -> [u64; 8] {
        [
            self.drive_commands,
            self.drive_rejected,
            self.watchdog_trips,
            self.encoder_reads,
            self.truth_poses,
            self.substeps,
            self.collisions,
            self.lag_skips,
        ]
    }

    /// `Health::errors`: rejected commands and lag skips.
    pub fn errors(&self) -> u64 {
        self.drive_rejected + self.lag_skips
    }
}

/// The simulated chair, boards and building.
pub struct World {
    plant: Plant,
    boards: MotorBoards,
    judge: Judge,
    sim_ns: u64,
    substep_ns: u64,
    max_lag_ns: u64,
    encoder_period_ns: u64,
    truth_period_ns: u64,
    verdict_period_ns: u64,
    next_encoder_ns: u64,
    next_truth_ns: u64,
    next_verdict_ns: u64,
    counters: WorldCounters,
}

fn ms_to_ns(ms: f64) -> u64 {
    (ms * 1e6).round().max(1.0) as u64
}

impl World {
    /// A world at monotonic time `now_ns` with the chair at `cfg.start`, at rest, boards at 0 V.
    /// `cfg` must have passed [`WorldConfig::validate`].
    pub fn new(
        cfg: &WorldConfig,
        map: Option<&GridMap>,
        now_ns: u64,
    ) -> Result<Self, wheelchair_model::ModelError> {
        let mut plant = Plant::new(cfg.chair, cfg.slip, cfg.seed)?;
        plant.set_pose(cfg.start[0], cfg.start[1], cfg.start[2]);
        let substep_ns = (1e9 / cfg.physics_rate_hz).round().max(1.0) as u64;
        plant.max_substep_s = substep_ns as f64 * 1e-9;
        let boards = MotorBoards::new(
            ms_to_ns(cfg.board_watchdog_ms),
            cfg.voltage_limit_v,
            cfg.chair.encoder_ticks_per_rev,
            cfg.encoder_noise_ticks,
            cfg.seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(17),
        );
        let mut judge = Judge::new(map, cfg.footprint_radius_m);
        judge.on_pose(cfg.start[0], cfg.start[1]);
        Ok(Self {
            plant,
            boards,
            judge,
            sim_ns: now_ns,
            substep_ns,
            max_lag_ns: (cfg.max_lag_s * 1e9) as u64,
            encoder_period_ns: ms_to_ns(cfg.encoder_period_ms),
            truth_period_ns: ms_to_ns(1e3 / cfg.truth_rate_hz),
            verdict_period_ns: ms_to_ns(1e3 / cfg.verdict_rate_hz),
            next_encoder_ns: now_ns,
            next_truth_ns: now_ns,
            next_verdict_ns: now_ns,
            counters: WorldCounters::default(),
        })
    }

    /// Sets the brake request of the drive commands that follow (see
    /// [`MotorBoards::set_brake_request`]).
    pub fn set_brake_request(&mut self, brake: bool) {
        self.boards.set_brake_request(brake);
    }

    /// Injects (or clears) frozen encoders `[left, right]` (see
    /// [`MotorBoards::set_frozen_encoders`]), for fault tests.
    pub fn set_frozen_encoders(&mut self, freeze: [bool; 2]) {
        self.boards.set_frozen_encoders(freeze);
    }

    /// A MotorDrive command taking effect at `at_ns`: the plant first runs up to `at_ns` with the
    /// old voltages (so the new ones take effect exactly then). If the world has already
    /// integrated past `at_ns`, the command takes effect at the world's current time.
    /// Returns what became due.
    pub fn on_drive(&mut self, volts: [f64; 2], at_ns: u64) -> Due {
        let at = at_ns.max(self.sim_ns);
        let due = self.advance_to(at);
        self.boards.on_drive(volts, at);
        due
    }

    /// Integrates up to `now_ns` in substeps of `1/physics_rate_hz` (the last one shorter; a step
    /// is also split where the board watchdog cuts the voltage) and returns the outputs due.
    pub fn advance_to(&mut self, now_ns: u64) -> Due {
        if now_ns.saturating_sub(self.sim_ns) > self.max_lag_ns {
            // Stalled (SIGSTOP, overload): skip the gap rather than simulate it in a burst.
            self.counters.lag_skips += 1;
            self.sim_ns = now_ns - self.substep_ns;
        }
        while self.sim_ns < now_ns {
            let mut h = self.substep_ns.min(now_ns - self.sim_ns);
            if let Some(dl) = self.boards.watchdog_deadline_ns() {
                if dl > self.sim_ns && dl < self.sim_ns + h {
                    h = dl - self.sim_ns;
                }
            }
            let volts = self.boards.applied(self.sim_ns);
            self.plant.set_brake(self.boards.brake_engaged());
            self.plant.step(h as f64 * 1e-9, volts);
            self.sim_ns += h;
            self.counters.substeps += 1;
            self.judge.on_pose(self.plant.x(), self.plant.y());
        }
        // Let the boards notice a watchdog expiry that falls exactly on now.
        self.boards.applied(self.sim_ns);
        let mut due = Due::default();
        if due_now(self.next_encoder_ns, self.encoder_period_ns, now_ns) {
            let c = self.boards.read_encoders(self.plant.wheel_angles());
            due.encoder = Some((c, now_ns));
            self.counters.encoder_reads += 1;
            self.next_encoder_ns = next_after(self.next_encoder_ns, self.encoder_period_ns, now_ns);
        }
        if due_now(self.next_truth_ns, self.truth_period_ns, now_ns) {
            let t = self.truth(now_ns);
            self.judge.record(TrajectorySample {
                t_s: self.plant.time_s(),
                x: t.x,
                y: t.y,
                theta: t.theta,
                v: t.v,
                omega: t.omega,
            });
            due.truth = Some(t);
            self.counters.truth_poses += 1;
            self.next_truth_ns = next_after(self.next_truth_ns, self.truth_period_ns, now_ns);
        }
        if due_now(self.next_verdict_ns, self.verdict_period_ns, now_ns) {
            due.verdict = Some(self.verdict(now_ns));
            self.next_verdict_ns = next_after(self.next_verdict_ns, self.verdict_period_ns, now_ns);
        }
        due
    }

    /// The true state now.
    pub fn truth(&self, stamp_ns: u64) -> Truth {
        let p = &self.plant;
        Truth {
            stamp_ns,
            x: p.x(),
            y: p.y(),
            theta: wrap_angle(p.theta()),
            v: p.v(),
            omega: p.omega(),
            wheel_speed: p.wheel_speeds(),
        }
    }

    /// The verdict now.
    pub fn verdict(&self, stamp_ns: u64) -> Verdict {
        Verdict {
            stamp_ns,
            sim_time_s: self.plant.time_s(),
            distance_m: self.judge.distance_m(),
            min_clearance_m: self.judge.min_clearance_m(),
            collisions: self.judge.collisions(),
            in_collision: self.judge.in_collision(),
        }
    }

    /// Health counters.
    pub fn counters(&self) -> WorldCounters {
        WorldCounters {
            drive_commands: self.boards.commands,
            drive_rejected: self.boards.rejected,
            watchdog_trips: self.boards.watchdog_trips,
            collisions: self.judge.collisions() as u64,
            ..self.counters
        }
    }

    /// The Health text at `now_ns`: the true pose, the smallest clearance so far and the
    /// collisions.
    pub fn status_text(&self, now_ns: u64) -> String {
        let t = self.truth(now_ns);
        format!(
            "x {:.2} y {:.2} th {:.2} clr {:.2} col {}",
            t.x,
            t.y,
            t.theta,
            self.judge.min_clearance_m(),
            self.counters().collisions
        )
    }

    /// The plant (for inspection).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The judge (trajectory, clearance).
    pub fn judge(&self) -> &Judge {
        &self.judge
    }

    /// Voltages the boards apply now, V.
    pub fn applied_volts(&self) -> [f64; 2] {
        self.plant.volts()
    }
}

/// Whether an output scheduled at `next` is due at `now`. Half a period early counts: the loop's
/// wake-ups run at the same period as the outputs, and a wake landing just before a boundary
/// must not postpone the output by a whole period (that would halve the rate under jitter).
fn due_now(next: u64, period: u64, now: u64) -> bool {
    now + period / 2 >= next
}

/// The boundary after `prev` for an output just sent at `now`, keeping the grid unless the loop
/// fell behind by a period or more (then restart the grid from `now`).
fn next_after(prev: u64, period: u64, now: u64) -> u64 {
    let next = prev + period;
    if due_now(next, period, now) {
        now + period
    } else {
        next
    }
}

/// Angle wrapping into (−π, π]: the workspace's one definition.
pub use shared_types::geometry::wrap_angle;

#[cfg(test)]
mod tests {
    use super::*;
    use wheelchair_model::encoder::TickDecoder;

    const MS: u64 = 1_000_000;
    const T0: u64 = 5_000_000_000;

    #[test]
    fn truth_and_verdict_fill_their_messages() {
        let t = Truth {
            stamp_ns: 7,
            x: 1.0,
            y: 2.0,
            theta: 0.5,
            v: 0.3,
            omega: -0.1,
            wheel_speed: [1.5, 1.4],
        };
        let mut m = TruthPose::default();
        t.write_to(&mut m);
        assert_eq!(
            (m.x, m.y, m.theta, m.v, m.omega),
            (1.0, 2.0, 0.5, 0.3, -0.1)
        );
        assert_eq!(m.wheel_speed, [1.5, 1.4]);
        let v = Verdict {
            stamp_ns: 7,
            sim_time_s: 3.0,
            distance_m: 1.2,
            min_clearance_m: 0.4,
            collisions: 2,
            in_collision: true,
        };
        let mut m = RunVerdict {
            _pad: [9; 3],
            ..Default::default()
        };
        v.write_to(&mut m);
        assert_eq!(
            (m.sim_time_s, m.distance_m, m.min_clearance_m),
            (3.0, 1.2, 0.4)
        );
        assert_eq!((m.collisions, m.in_collision, m._pad), (2, 1, [0; 3]));
    }

    #[test]
    fn health_slots_and_text_follow_the_crate_doc() {
        let cfg = WorldConfig {
            start: [1.0, 2.0, 0.5],
            ..Default::default()
        };
        let mut w = World::new(&cfg, None, T0).unwrap();
        w.on_drive([f64::NAN, 0.0], T0 + MS);
        w.on_drive([1.0, 1.0], T0 + 2 * MS);
        let c = w.counters();
        let h = c.health();
        assert_eq!((h[0], h[1]), (c.drive_commands, 1));
        assert_eq!(h[5], c.substeps);
        assert_eq!(h[7], c.lag_skips);
        assert_eq!(c.errors(), 1 + c.lag_skips);
        // An empty world: the clearance is infinite.
        assert_eq!(
            w.status_text(T0 + 2 * MS),
            "x 1.00 y 2.00 th 0.50 clr inf col 0"
        );
    }

    #[test]
    fn publication_rates_follow_the_config() {
        // Wakes every 2 ms for 1 s: 500 encoder reads; truth and verdict are due at once on the
        // first wake and then once per period: 1 + 100 truth poses, 1 + 10 verdicts.
        let mut w = World::new(&WorldConfig::default(), None, T0).unwrap();
        let (mut e, mut t, mut v) = (0, 0, 0);
        for k in 1..=500 {
            let d = w.advance_to(T0 + k * 2 * MS);
            e += d.encoder.is_some() as u32;
            t += d.truth.is_some() as u32;
            v += d.verdict.is_some() as u32;
        }
        assert_eq!((e, t, v), (500, 101, 11));
        assert_eq!(w.counters().substeps, 1000, "1 ms substeps");
    }

    #[test]
    fn drive_moves_the_chair_and_encoders_track_the_wheels() {
        let cfg = WorldConfig {
            start: [1.0, 2.0, 0.0],
            ..Default::default()
        };
        let mut w = World::new(&cfg, None, T0).unwrap();
        let mut dec = [TickDecoder::new(8192), TickDecoder::new(8192)];
        let mut first = None;
        for k in 1..=1000u64 {
            let now = T0 + k * 2 * MS;
            let d = if k % 10 == 0 {
                w.on_drive([6.0, 6.0], now)
            } else {
                w.advance_to(now)
            };
            if let Some((c, _)) = d.encoder {
                for i in 0..2 {
                    dec[i].update(c[i], 0.002);
                }
                first.get_or_insert(w.plant().wheel_angles());
            }
        }
        let p = w.plant();
        // 6 V on the loaded chair: steady 0.95·6 V·r ≈ 1.2 m/s, mechanical τ ≈ 6 s, so about
        // 0.36 m in 2 s.
        assert!(
            p.x() > 1.3 && (p.y() - 2.0).abs() < 1e-9,
            "moved straight: {} {}",
            p.x(),
            p.y()
        );
        let tick = std::f64::consts::TAU / 8192.0;
        for (i, d) in dec.iter().enumerate() {
            let truth = p.wheel_angles()[i] - first.unwrap()[i];
            assert!(
                (d.angle_rad() - truth).abs() <= 2.0 * tick,
                "wheel {i}: {} vs {truth}",
                d.angle_rad()
            );
        }
    }

    #[test]
    fn board_watchdog_cuts_voltage_100ms_after_the_last_command() {
        let mut w = World::new(&WorldConfig::default(), None, T0).unwrap();
        w.on_drive([8.0, 8.0], T0);
        w.advance_to(T0 + 99 * MS);
        assert_eq!(w.applied_volts(), [8.0, 8.0]);
        let v_at_cut = w.plant().v();
        w.advance_to(T0 + 101 * MS);
        assert_eq!(w.applied_volts(), [0.0, 0.0]);
        assert_eq!(w.counters().watchdog_trips, 1);
        // With 0 V the motors brake through back-EMF (a short circuit through Rm): the chair slows.
        for k in 51..1500 {
            w.advance_to(T0 + k * 2 * MS);
        }
        assert!(
            w.plant().v() < 0.8 * v_at_cut,
            "{} vs {v_at_cut}",
            w.plant().v()
        );
    }

    #[test]
    fn driving_into_a_wall_counts_a_collision() {
        use shared_types::msg::CELL_MAX;
        let mut m = GridMap::unknown(300, 40, 0.05, 0.0, 0.0);
        for j in 0..40 {
            for i in 0..300 {
                let k = m.index(i, j);
                m.cells[k] = if i == 60 { CELL_MAX } else { 0 };
            }
        }
        // Wall face at x = 3.0; start 1 m before it facing it; the map ends at x = 15 (far enough
        // that its edge, which also counts as a wall, is never reached in 8 s).
        let cfg = WorldConfig {
            start: [2.0, 1.0, 0.0],
            ..Default::default()
        };
        let mut w = World::new(&cfg, Some(&m), T0).unwrap();
        let mut last = None;
        for k in 1..=4000u64 {
            let now = T0 + k * 2 * MS;
            let d = if k % 10 == 0 {
                w.on_drive([10.0, 10.0], now)
            } else {
                w.advance_to(now)
            };
            last = d.verdict.or(last);
        }
        let v = last.unwrap();
        assert!(
            w.plant().x() > 3.0,
            "the world does not stop the chair: x = {}",
            w.plant().x()
        );
        assert_eq!(v.collisions, 1);
        assert!(v.min_clearance_m < 0.0);
    }

    #[test]
    fn a_stall_is_skipped_not_replayed() {
        let mut w = World::new(&WorldConfig::default(), None, T0).unwrap();
        w.advance_to(T0 + 10 * MS);
        w.advance_to(T0 + 10_000 * MS);
        assert_eq!(w.counters().lag_skips, 1);
        assert!(w.plant().time_s() < 0.02, "sim time {}", w.plant().time_s());
    }
}
