//! The KLD-sampling bound (Fox 2003; the seed's algorithm 4.1) and the histogram it counts
//! occupied bins in.
//!
//! After `k` bins of the `(x, y, theta)` histogram hold at least one particle, the number of
//! samples needed so that, with probability `1 - delta`, the Kullback-Leibler distance between
//! the sample-based maximum-likelihood estimate and the true posterior stays below `epsilon`, is
//! the Wilson-Hilferty approximation of the chi-square quantile:
//!
//! `M_x = (k - 1) / (2 epsilon) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z_{1-delta})^3`
//!
//! where `z_{1-delta}` is the upper `1 - delta` quantile of the standard normal distribution
//! (2.326 for `delta = 0.01`), not `delta` itself.

/// Inverse of the standard normal CDF (Acklam's rational approximation, relative error below
/// 1.2e-9 over the open interval (0, 1)), so `z_{1-delta} = inverse_normal_cdf(1 - delta)`.
/// Returns `-inf`/`+inf` at 0 and 1 and NaN outside `[0, 1]`.
pub fn inverse_normal_cdf(p: f64) -> f64 {
    if p.is_nan() || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969683028665376e+01,
        2.209460984245205e+02,
        -2.759285104469687e+02,
        1.383_577_518_672_69e2,
        -3.066479806614716e+01,
        2.506628277459239e+00,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e+01,
        1.615858368580409e+02,
        -1.556989798598866e+02,
        6.680131188771972e+01,
        -1.328068155288572e+01,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-03,
        -3.223964580411365e-01,
        -2.400758277161838e+00,
        -2.549732539343734e+00,
        4.374664141464968e+00,
        2.938163982698783e+00,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-03,
        3.224671290700398e-01,
        2.445134137142996e+00,
        3.754408661907416e+00,
    ];
    const P_LOW: f64 = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    };
    // One Halley step on erfc refines the result to full double precision.
    let e = 0.5 * erfc(-x / std::f64::consts::SQRT_2) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// Complementary error function (W. J. Cody's rational Chebyshev form via the Numerical Recipes
/// `erfcc` approximation, fractional error below 1.2e-7), used for the refinement step above.
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.26551223
            + t * (1.00002368
                + t * (0.37409196
                    + t * (0.09678418
                        + t * (-0.18628806
                            + t * (0.27886807
                                + t * (-1.13520398
                                    + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277)))))))))
            .exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// The KLD bound of algorithm 4.1: the number of samples `M_x(k, epsilon, delta)` for `k`
/// occupied bins, at least `min` and at most `max`. For `k <= 1` the bound is zero (a single
/// bin needs no more samples to describe), so the answer is `min`, not `max`.
/// `z` is `z_{1-delta}` (see [`inverse_normal_cdf`]).
pub fn kld_sample_bound(k: usize, epsilon: f64, z: f64, min: usize, max: usize) -> usize {
    if k <= 1 {
        return min.min(max);
    }
    let km1 = (k - 1) as f64;
    let a = 2.0 / (9.0 * km1);
    let b = 1.0 - a + a.sqrt() * z;
    let mx = km1 / (2.0 * epsilon) * b * b * b;
    (mx.ceil() as usize).clamp(min, max)
}

/// A set of occupied `(x, y, theta)` bins: open addressing over packed keys, cleared in O(1) by
/// bumping a generation counter, so counting bins in the sampling loop costs one hash probe per
/// particle and no allocation.
#[derive(Clone)]
pub struct BinSet {
    keys: Vec<u64>,
    generation: Vec<u32>,
    current: u32,
    len: usize,
    mask: usize,
}

/// Packs integer bin coordinates into one key (21 bits each, wrapping, which is harmless: two
/// bins 2^21 cells apart never meet in a building-sized map).
pub fn pack_bin(ix: i64, iy: i64, it: i64) -> u64 {
    let m = (1u64 << 21) - 1;
    ((ix as u64) & m) | (((iy as u64) & m) << 21) | (((it as u64) & m) << 42)
}

impl BinSet {
    /// A set that holds up to `capacity` bins without degrading (it is sized to twice that).
    pub fn with_capacity(capacity: usize) -> Self {
        let n = (capacity * 2).next_power_of_two().max(64);
        Self {
            keys: vec![0; n],
            generation: vec![0; n],
            current: 1,
            len: 0,
            mask: n - 1,
        }
    }

    /// Empties the set.
    pub fn clear(&mut self) {
        self.len = 0;
        self.current = self.current.wrapping_add(1);
        if self.current == 0 {
            self.generation.fill(0);
            self.current = 1;
        }
    }

    /// Number of distinct bins inserted since the last [`clear`](Self::clear).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no bin is occupied.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Inserts `key`; returns true when the bin was empty before.
    pub fn insert(&mut self, key: u64) -> bool {
        if self.len * 2 >= self.keys.len() {
            self.grow();
        }
        let mut h = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 17) as usize & self.mask;
        loop {
            if self.generation[h] != self.current {
                self.generation[h] = self.current;
                self.keys[h] = key;
                self.len += 1;
                return true;
            }
            if self.keys[h] == key {
                return false;
            }
            h = (h + 1) & self.mask;
        }
    }

    fn grow(&mut self) {
        let old: Vec<u64> = (0..self.keys.len())
            .filter(|&h| self.generation[h] == self.current)
            .map(|h| self.keys[h])
            .collect();
        let n = self.keys.len() * 2;
        *self = Self {
            keys: vec![0; n],
            generation: vec![0; n],
            current: 1,
            len: 0,
            mask: n - 1,
        };
        for k in old {
            self.insert(k);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_quantiles_match_tables() {
        // Standard normal table values (to 6 decimals).
        for (p, z) in [
            (0.5, 0.0),
            (0.9, 1.281552),
            (0.95, 1.644854),
            (0.99, 2.326348),
            (0.999, 3.090232),
            (0.01, -2.326348),
            (1e-6, -4.753424),
        ] {
            let got = inverse_normal_cdf(p);
            assert!((got - z).abs() < 2e-6, "p={p}: {got} vs {z}");
        }
        assert!(inverse_normal_cdf(1.5).is_nan());
    }

    #[test]
    fn kld_bound_matches_fox_and_handles_one_bin() {
        let z = inverse_normal_cdf(1.0 - 0.01);
        // k = 2 (one degree of freedom): chi^2_{1, 0.99} = 6.635, so M = 6.635 / (2 * 0.05)
        // = 66.3; Wilson-Hilferty gives 66.9 at one degree of freedom (within 1 %).
        let m = kld_sample_bound(2, 0.05, z, 0, 1_000_000);
        assert!((65..=68).contains(&m), "{m}");
        // k = 101: chi^2_{100, 0.99} = 135.807, M = 1358.07 / ... = 1358.1 (epsilon 0.05).
        let m = kld_sample_bound(101, 0.05, z, 0, 1_000_000);
        assert!((1355..=1362).contains(&m), "{m}");
        // One bin: the bound is zero, so the minimum, not the maximum.
        assert_eq!(kld_sample_bound(1, 0.05, z, 100, 5000), 100);
        assert_eq!(kld_sample_bound(0, 0.05, z, 100, 5000), 100);
        // Passing delta (0.99) as z, the mistake the issue names, would give a smaller bound.
        assert!(kld_sample_bound(101, 0.05, 0.99, 0, 1_000_000) < 1200);
    }

    #[test]
    fn bin_set_counts_distinct_keys_and_clears() {
        let mut s = BinSet::with_capacity(4);
        for round in 0..3 {
            s.clear();
            let mut n = 0;
            for k in 0..1000i64 {
                if s.insert(pack_bin(k % 37, -(k % 11), k % 5 + round)) {
                    n += 1;
                }
            }
            // lcm(37, 11, 5) = 2035 > 1000, so every k below 1000 is its own bin.
            assert_eq!(n, 1000);
            assert_eq!(s.len(), 1000);
            assert!(!s.insert(pack_bin(0, 0, round)));
        }
    }
}
