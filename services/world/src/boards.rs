//! The two simulated motor boards: the output board applies the commanded armature voltages and
//! has its own watchdog (0 V when no command came for `watchdog`), the input board reports each
//! wheel's 8-bit encoder counter.

use wheelchair_model::encoder::Encoder;

/// The output and input boards of both wheels.
#[derive(Debug, Clone)]
pub struct MotorBoards {
    watchdog_ns: u64,
    limit_v: f64,
    commanded: [f64; 2],
    last_command_ns: Option<u64>,
    tripped: bool,
    /// Brakes asked for by the latest drive command.
    brake_requested: bool,
    encoders: [Encoder; 2],
    /// Injected fault: these encoders report their last count whatever the wheel does.
    freeze: [bool; 2],
    /// The count each frozen encoder keeps reporting.
    frozen: [Option<u8>; 2],
    /// Drive commands accepted.
    pub commands: u64,
    /// Drive commands rejected (NaN or infinite voltage).
    pub rejected: u64,
    /// Times the watchdog cut the voltage after commands stopped.
    pub watchdog_trips: u64,
}

impl MotorBoards {
    /// Boards with a `watchdog_ns` command watchdog, a ±`limit_v` output limit, and encoders of
    /// `ticks_per_rev` ticks with `noise_ticks` read noise (left seeded `seed`, right `seed + 1`).
    pub fn new(
        watchdog_ns: u64,
        limit_v: f64,
        ticks_per_rev: u32,
        noise_ticks: f64,
        seed: u64,
    ) -> Self {
        Self {
            watchdog_ns,
            limit_v,
            commanded: [0.0; 2],
            last_command_ns: None,
            tripped: false,
            encoders: [
                Encoder::new(ticks_per_rev, noise_ticks, seed),
                Encoder::new(ticks_per_rev, noise_ticks, seed.wrapping_add(1)),
            ],
            freeze: [false; 2],
            frozen: [None; 2],
            commands: 0,
            rejected: 0,
            watchdog_trips: 0,
            brake_requested: false,
        }
    }

    /// A drive command `[left, right]` V arriving at `now_ns`. Non-finite values reject the whole
    /// command (the last valid one stays, and keeps aging towards the watchdog); others are
    /// clamped to the limit. Returns whether it was accepted.
    pub fn on_drive(&mut self, volts: [f64; 2], now_ns: u64) -> bool {
        if !volts.iter().all(|v| v.is_finite()) {
            self.rejected += 1;
            return false;
        }
        self.commanded = volts.map(|v| v.clamp(-self.limit_v, self.limit_v));
        self.last_command_ns = Some(now_ns);
        self.tripped = false;
        self.commands += 1;
        true
    }

    /// The voltages applied at `now_ns`: the last command while it is younger than the watchdog,
    /// else 0 V (and before the first command).
    pub fn applied(&mut self, now_ns: u64) -> [f64; 2] {
        match self.last_command_ns {
            Some(t) if now_ns.saturating_sub(t) < self.watchdog_ns => self.commanded,
            Some(_) => {
                if !self.tripped {
                    self.tripped = true;
                    self.watchdog_trips += 1;
                }
                [0.0; 2]
            }
            None => [0.0; 2],
        }
    }

    /// Whether the boards hold the parking brakes: before the first command and after a
    /// watchdog trip (a board that is not driving brakes, like a powered chair's controller).
    pub fn brake_engaged(&self) -> bool {
        self.last_command_ns.is_none() || self.tripped || self.brake_requested
    }

    /// The brake request that came with the latest drive command (`MotorDrive.brake`).
    pub fn set_brake_request(&mut self, brake: bool) {
        self.brake_requested = brake;
    }

    /// When the watchdog will cut the current command, ns (None: not driving).
    pub fn watchdog_deadline_ns(&self) -> Option<u64> {
        match self.last_command_ns {
            Some(t) if !self.tripped => Some(t + self.watchdog_ns),
            _ => None,
        }
    }

    /// The input board's counters for wheel angles `[left, right]` rad; a frozen encoder
    /// reports the count it had when it froze.
    pub fn read_encoders(&mut self, wheel_angles: [f64; 2]) -> [u8; 2] {
        let mut c = [0u8; 2];
        for k in 0..2 {
            let live = self.encoders[k].read(wheel_angles[k]);
            c[k] = if self.freeze[k] {
                *self.frozen[k].get_or_insert(live)
            } else {
                self.frozen[k] = None;
                live
            };
        }
        c
    }

    /// Injects (or clears) a frozen encoder per wheel `[left, right]`.
    pub fn set_frozen_encoders(&mut self, freeze: [bool; 2]) {
        self.freeze = freeze;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn watchdog_zeroes_after_100ms_of_silence() {
        let mut b = MotorBoards::new(100 * MS, 12.0, 8192, 0.0, 0);
        assert_eq!(b.applied(0), [0.0; 2], "zero before the first command");
        assert!(b.brake_engaged(), "parked before the first command");
        assert!(b.on_drive([3.0, 20.0], 10 * MS));
        assert_eq!(
            b.applied(109 * MS),
            [3.0, 12.0],
            "clamped, still fresh at 99 ms"
        );
        assert!(!b.brake_engaged());
        assert_eq!(b.applied(110 * MS), [0.0; 2], "cut at 100 ms");
        assert!(b.brake_engaged(), "a tripped board brakes");
        assert_eq!(b.watchdog_trips, 1);
        b.applied(200 * MS);
        assert_eq!(b.watchdog_trips, 1, "one trip per silence");
        assert!(b.on_drive([1.0, 1.0], 300 * MS));
        assert_eq!(
            b.applied(301 * MS),
            [1.0, 1.0],
            "a new command drives again"
        );
    }

    #[test]
    fn a_frozen_encoder_keeps_its_count_while_the_wheel_turns_and_counts_again_when_cleared() {
        let mut b = MotorBoards::new(100 * MS, 12.0, 8192, 0.0, 0);
        let before = b.read_encoders([0.1, 0.1]);
        b.set_frozen_encoders([true, false]);
        let frozen = b.read_encoders([0.2, 0.2]);
        assert_eq!(frozen[0], b.read_encoders([0.3, 0.3])[0], "left frozen");
        assert_ne!(frozen[1], before[1], "right counts");
        b.set_frozen_encoders([false, false]);
        assert_ne!(
            b.read_encoders([0.4, 0.4])[0],
            frozen[0],
            "left counts again"
        );
    }

    #[test]
    fn non_finite_commands_are_rejected_and_do_not_refresh_the_watchdog() {
        let mut b = MotorBoards::new(100 * MS, 12.0, 8192, 0.0, 0);
        b.on_drive([2.0, 2.0], 0);
        assert!(!b.on_drive([f64::NAN, 1.0], 50 * MS));
        assert_eq!(b.rejected, 1);
        assert_eq!(b.applied(60 * MS), [2.0, 2.0]);
        assert_eq!(
            b.applied(100 * MS),
            [0.0; 2],
            "the NaN did not extend the watchdog"
        );
    }
}
