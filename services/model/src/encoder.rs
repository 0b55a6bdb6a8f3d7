//! Wheel encoders as the seed's motor input interface reports them: an 8-bit tick counter per
//! wheel, read once per period, wrapping at 256. The reader differences consecutive counters as a
//! signed 8-bit number, so it tells motion apart only while a wheel moves fewer than 128 ticks
//! between reads (at the default 8192 ticks/rev and 2 ms reads: up to 49 rad/s).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::TAU;

/// Quantizes a wheel angle into the board's 8-bit wrapping counter, with optional seeded noise.
#[derive(Debug, Clone)]
pub struct Encoder {
    ticks_per_rev: u32,
    noise_std_ticks: f64,
    rng: ChaCha8Rng,
}

impl Encoder {
    /// An encoder with `ticks_per_rev` ticks per wheel revolution and Gaussian read noise of
    /// `noise_std_ticks` ticks (0 = exact), seeded with `seed`. The noise jitters each read (edge
    /// timing, vibration) and does not accumulate.
    pub fn new(ticks_per_rev: u32, noise_std_ticks: f64, seed: u64) -> Self {
        let noise = if noise_std_ticks.is_finite() {
            noise_std_ticks.max(0.0)
        } else {
            0.0
        };
        Self {
            ticks_per_rev: ticks_per_rev.max(1),
            noise_std_ticks: noise,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Total ticks (not wrapped) for wheel angle `angle_rad`, before noise: ⌊angle/2π · N⌋.
    pub fn ticks(&self, angle_rad: f64) -> i64 {
        (angle_rad / TAU * self.ticks_per_rev as f64).floor() as i64
    }

    /// The 8-bit counter the board reports for wheel angle `angle_rad`.
    pub fn read(&mut self, angle_rad: f64) -> u8 {
        let mut t = angle_rad / TAU * self.ticks_per_rev as f64;
        if self.noise_std_ticks > 0.0 {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            t += self.noise_std_ticks * n;
        }
        (t.floor() as i64).rem_euclid(256) as u8
    }

    /// Ticks per wheel revolution.
    pub fn ticks_per_rev(&self) -> u32 {
        self.ticks_per_rev
    }
}

/// One decoded encoder read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickReading {
    /// Ticks since the previous read, from the wrapped difference (−128..=127).
    pub delta_ticks: i64,
    /// Wheel angle accumulated since the decoder's first read, rad.
    pub angle_rad: f64,
    /// Wheel speed over the last interval, rad/s (0 on the first read or a non-positive interval).
    pub speed_rad_s: f64,
}

/// Turns consecutive 8-bit counters into wheel angle and speed.
#[derive(Debug, Clone)]
pub struct TickDecoder {
    ticks_per_rev: u32,
    last: Option<u8>,
    total_ticks: i64,
}

impl TickDecoder {
    /// A decoder for `ticks_per_rev` ticks per wheel revolution; its first read sets the zero.
    pub fn new(ticks_per_rev: u32) -> Self {
        Self {
            ticks_per_rev: ticks_per_rev.max(1),
            last: None,
            total_ticks: 0,
        }
    }

    /// Radians per tick.
    pub fn rad_per_tick(&self) -> f64 {
        TAU / self.ticks_per_rev as f64
    }

    /// Feeds the counter read `dt_s` seconds after the previous one.
    pub fn update(&mut self, counter: u8, dt_s: f64) -> TickReading {
        let delta = match self.last {
            Some(prev) => counter.wrapping_sub(prev) as i8 as i64,
            None => 0,
        };
        self.last = Some(counter);
        self.total_ticks += delta;
        let step = delta as f64 * self.rad_per_tick();
        let speed = if dt_s > 0.0 && dt_s.is_finite() {
            step / dt_s
        } else {
            0.0
        };
        TickReading {
            delta_ticks: delta,
            angle_rad: self.total_ticks as f64 * self.rad_per_tick(),
            speed_rad_s: speed,
        }
    }

    /// The tick delta since the previous read that is congruent to `counter − previous` modulo
    /// 256 and nearest `predicted_ticks` (the caller's expectation, e.g. speed × interval / rad
    /// per tick): unwraps the 8-bit counter across a read gap as long as the true motion is within
    /// ±128 ticks of the prediction. With a prediction of 0 it is the signed 8-bit difference of
    /// [`TickDecoder::update`]. `None` before the first read (or after [`TickDecoder::resync`]).
    /// Does not change the decoder: commit the chosen delta with [`TickDecoder::advance`].
    pub fn delta_near(&self, counter: u8, predicted_ticks: f64) -> Option<i64> {
        let prev = self.last?;
        let base = counter.wrapping_sub(prev) as i64; // 0..=255
        let p = if predicted_ticks.is_finite() {
            predicted_ticks.clamp(-1e12, 1e12)
        } else {
            0.0
        };
        let k = ((p - base as f64) / 256.0).round() as i64;
        Some(base + 256 * k)
    }

    /// Commits a read: `counter` becomes the baseline and `delta_ticks` (from
    /// [`TickDecoder::delta_near`]; ignored on the first read, which sets the zero) is added to
    /// the accumulated angle. Returns the accumulated angle, rad.
    pub fn advance(&mut self, counter: u8, delta_ticks: i64) -> f64 {
        if self.last.is_some() {
            self.total_ticks += delta_ticks;
        }
        self.last = Some(counter);
        self.angle_rad()
    }

    /// Forgets the previous counter (after a gap too long to difference safely): the next read
    /// sets a new baseline and reports speed 0; the accumulated angle is kept.
    pub fn resync(&mut self) {
        self.last = None;
    }

    /// Accumulated wheel angle, rad.
    pub fn angle_rad(&self) -> f64 {
        self.total_ticks as f64 * self.rad_per_tick()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoder_follows_the_angle_through_wraps_both_ways() {
        // A wheel at 12 rad/s forward then backward, read every 2 ms: the decoded angle stays
        // within one tick of the true angle across many 8-bit wraps.
        let n = 8192;
        let mut enc = Encoder::new(n, 0.0, 0);
        let mut dec = TickDecoder::new(n);
        let tick = TAU / n as f64;
        let mut angle = 0.3; // arbitrary start: the decoder zeroes on its first read
        let start = enc.ticks(angle) as f64 * tick;
        dec.update(enc.read(angle), 0.002);
        for k in 0..2000 {
            let w = if k < 1000 { 12.0 } else { -12.0 };
            angle += w * 0.002;
            let r = dec.update(enc.read(angle), 0.002);
            assert!(
                (r.angle_rad - (angle - start)).abs() <= tick * 1.0001,
                "k {k}: {} vs {}",
                r.angle_rad,
                angle - start
            );
            // Speed within one tick per period of the truth.
            assert!(
                (r.speed_rad_s - w).abs() <= tick / 0.002 + 1e-9,
                "speed {}",
                r.speed_rad_s
            );
        }
    }

    #[test]
    fn delta_near_the_prediction_unwraps_a_gap_of_several_wraps() {
        // 700 ticks between two reads (2.7 wraps): the signed difference says -68, the
        // prediction 690 (1.4 % off) picks the true 700; a prediction 130 ticks off picks a wrong
        // congruent delta (the limit the caller's uncertainty must respect).
        let mut enc = Encoder::new(8192, 0.0, 0);
        let mut dec = TickDecoder::new(8192);
        let tick = TAU / 8192.0;
        dec.advance(enc.read(0.5 * tick), 0);
        let c = enc.read(700.5 * tick);
        assert_eq!(dec.delta_near(c, 0.0), Some(-68));
        assert_eq!(dec.delta_near(c, 690.0), Some(700));
        assert_eq!(dec.delta_near(c, 700.0 - 127.0), Some(700));
        assert_eq!(dec.delta_near(c, 700.0 - 130.0), Some(444));
        assert_eq!(dec.delta_near(c, -600.0), Some(-580));
        assert!((dec.advance(c, 700) - 700.0 * tick).abs() < 1e-12);
        dec.resync();
        assert_eq!(dec.delta_near(c, 5.0), None);
    }

    #[test]
    fn counter_wraps_at_256() {
        let mut enc = Encoder::new(256, 0.0, 0);
        assert_eq!(enc.read(0.0), 0);
        assert_eq!(enc.read(TAU * 255.5 / 256.0), 255);
        assert_eq!(enc.read(TAU), 0);
        assert_eq!(enc.read(-TAU / 256.0 * 0.5), 255);
    }

    #[test]
    fn noise_is_seeded_and_does_not_accumulate() {
        let mut a = Encoder::new(8192, 1.0, 5);
        let mut b = Encoder::new(8192, 1.0, 5);
        let mut dec = TickDecoder::new(8192);
        let mut same = true;
        for k in 0..5000 {
            let ang = k as f64 * 0.01;
            let (ra, rb) = (a.read(ang), b.read(ang));
            same &= ra == rb;
            dec.update(ra, 0.002);
        }
        assert!(same, "same seed, same reads");
        let truth = a.ticks(4999.0 * 0.01) as f64 * dec.rad_per_tick();
        // 1-tick std jitter: the final angle is within ±5 ticks (5 σ), not a random walk.
        assert!(
            (dec.angle_rad() - truth).abs() < 5.0 * dec.rad_per_tick(),
            "{} vs {truth}",
            dec.angle_rad()
        );
    }
}
