//! The recursive Bayes occupancy update of eq. 3.2, in log-odds form.
//!
//! Eq. 3.2 fuses a cell's prior occupancy `p` with the inverse sensor model `s = p(m | z)`:
//!
//! ```text
//! p' = s p / (s p + (1 - s)(1 - p))        (every cell starting at p0 = 0.5)
//! ```
//!
//! Dividing by the complementary expression turns it into one addition per cell:
//! `l' = l + logit(s) - logit(p0)` with `logit(p) = ln(p / (1 - p))` and `logit(0.5) = 0`.
//! Cells are stored as fixed-point log-odds ([`LogOdds`], thousandths) so an update is an
//! integer add and a clamp; the clamp keeps a cell able to change again after a long
//! observation (a person who stood still for a minute is still erased in a few scans).

/// Fixed-point log-odds: thousandths of a natural-log odds ratio.
pub type LogOdds = i16;

/// Scale of [`LogOdds`]: stored value = log-odds x `LOGODDS_SCALE`.
pub const LOGODDS_SCALE: f32 = 1000.0;

/// Stored value of a cell that was never observed.
pub const LOGODDS_UNKNOWN: LogOdds = i16::MIN;

/// `ln(p / (1 - p))`, the log-odds of probability `p` (finite for `p` in (0, 1)).
pub fn logit(p: f32) -> f32 {
    (p / (1.0 - p)).ln()
}

/// The probability of log-odds `l`: `1 - 1 / (1 + e^l)`.
pub fn probability(l: f32) -> f32 {
    1.0 - 1.0 / (1.0 + l.exp())
}

/// Eq. 3.2 in probability form: the posterior occupancy of a cell with prior `prior` after a
/// reading whose inverse sensor model says `sensor` (both probabilities in (0, 1)).
pub fn bayes_update(prior: f32, sensor: f32) -> f32 {
    let num = sensor * prior;
    num / (num + (1.0 - sensor) * (1.0 - prior))
}

/// Eq. 3.2 in log-odds form, `l + logit(s) - logit(0.5)`; identical mathematics to
/// [`bayes_update`], one addition.
pub fn bayes_update_logodds(prior_l: f32, sensor: f32) -> f32 {
    prior_l + logit(sensor) - logit(0.5)
}

/// Quantizes a real log-odds value (saturating; never returns [`LOGODDS_UNKNOWN`]).
pub fn quantize(l: f32) -> LogOdds {
    (l * LOGODDS_SCALE)
        .round()
        .clamp(LOGODDS_UNKNOWN as f32 + 1.0, i16::MAX as f32) as LogOdds
}

/// The real log-odds of a stored value (not meaningful for [`LOGODDS_UNKNOWN`]).
pub fn dequantize(q: LogOdds) -> f32 {
    q as f32 / LOGODDS_SCALE
}

/// The clamped fixed-point update rule and the cell-value lookup table for one configuration.
#[derive(Clone, Debug)]
pub struct Clamp {
    /// Lowest stored log-odds (most certainly free).
    pub min: LogOdds,
    /// Highest stored log-odds (most certainly occupied).
    pub max: LogOdds,
    /// `cell_value[q - min]` = the message cell value (0..=254) of stored value `q`.
    cell_value: Vec<u8>,
}

impl Clamp {
    /// Clamp bounds from probabilities (`p_min < 0.5 < p_max`).
    pub fn new(p_min: f32, p_max: f32) -> Self {
        let min = quantize(logit(p_min));
        let max = quantize(logit(p_max));
        let cell_value = (min..=max)
            .map(|q| shared_types::cell_from_probability(probability(dequantize(q))))
            .collect();
        Self {
            min,
            max,
            cell_value,
        }
    }

    /// One update of a stored cell with fixed-point evidence `delta` (`logit(s)`, eq. 3.2);
    /// an unknown cell starts from the prior 0.5 (log-odds 0).
    #[inline]
    pub fn update(&self, cell: LogOdds, delta: i32) -> LogOdds {
        let base = if cell == LOGODDS_UNKNOWN {
            0
        } else {
            cell as i32
        };
        (base + delta).clamp(self.min as i32, self.max as i32) as LogOdds
    }

    /// Clamps an arbitrary stored value (e.g. one read from a prior map) into the bounds.
    pub fn clamp(&self, q: LogOdds) -> LogOdds {
        if q == LOGODDS_UNKNOWN {
            q
        } else {
            q.clamp(self.min, self.max)
        }
    }

    /// The message cell value (0..=254, or 255 for unknown) of a stored value.
    #[inline]
    pub fn cell_value(&self, q: LogOdds) -> u8 {
        if q == LOGODDS_UNKNOWN {
            shared_types::CELL_UNKNOWN
        } else {
            self.cell_value[(q.clamp(self.min, self.max) - self.min) as usize]
        }
    }

    /// The stored value for a message cell value (255 = unknown), clamped into the bounds.
    pub fn from_cell_value(&self, v: u8) -> LogOdds {
        match shared_types::cell_probability(v) {
            None => LOGODDS_UNKNOWN,
            Some(p) => quantize(logit(p.clamp(1e-4, 1.0 - 1e-4))).clamp(self.min, self.max),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Example 3.3.1 of the seed: prior 0.52, sensor model 0.56, posterior 0.58 (the seed
    /// quotes two decimals, hence the 0.005 tolerance).
    #[test]
    fn example_3_3_1_is_reproduced() {
        let p = bayes_update(0.52, 0.56);
        assert!((p - 0.58).abs() < 0.005, "probability form: {p}");
        let l = bayes_update_logodds(logit(0.52), 0.56);
        assert!((probability(l) - 0.58).abs() < 0.005, "log-odds form: {l}");
        // Both forms are the same mathematics, to float precision.
        assert!((probability(l) - p).abs() < 1e-6);
        // And the fixed-point grid update gives the same cell value.
        let c = Clamp::new(0.12, 0.97);
        let cell = quantize(logit(0.52));
        let after = c.update(cell, quantize(logit(0.56)) as i32);
        let back = probability(dequantize(after));
        assert!((back - 0.58).abs() < 0.005, "fixed point: {back}");
        assert_eq!(
            c.cell_value(after),
            shared_types::cell_from_probability(0.58),
            "message cell value of the posterior"
        );
    }

    #[test]
    fn clamping_keeps_a_saturated_cell_changeable() {
        let c = Clamp::new(0.12, 0.97);
        let mut q = LOGODDS_UNKNOWN;
        for _ in 0..1000 {
            q = c.update(q, quantize(logit(0.7)) as i32);
        }
        assert_eq!(q, c.max, "saturates at the clamp");
        // From the clamp, free evidence of 0.35 brings it below 0.5 in a bounded number of steps.
        let mut steps = 0;
        while probability(dequantize(q)) >= 0.5 {
            q = c.update(q, quantize(logit(0.35)) as i32);
            steps += 1;
        }
        // logit(0.97) / -logit(0.35) = 3.476 / 0.619 = 5.6, so 6 updates.
        assert_eq!(steps, 6);
    }

    #[test]
    fn cell_values_round_trip_through_the_table() {
        let c = Clamp::new(0.12, 0.97);
        assert_eq!(c.cell_value(LOGODDS_UNKNOWN), shared_types::CELL_UNKNOWN);
        assert_eq!(
            c.from_cell_value(shared_types::CELL_UNKNOWN),
            LOGODDS_UNKNOWN
        );
        for v in [31u8, 60, 127, 200, 246] {
            let back = c.cell_value(c.from_cell_value(v));
            assert!((back as i32 - v as i32).abs() <= 1, "{v} -> {back}");
        }
        // Values beyond the clamp saturate at it.
        assert_eq!(c.from_cell_value(0), c.min);
        assert_eq!(c.from_cell_value(254), c.max);
    }
}
