//! Branch-free f32 `ln` and `exp`, so that the loops over them vectorise (libm's are one
//! call per element), and `exp` over a whole slice with AVX2 where the CPU has it.

/// ln x in f32 for x > 0 (subnormals included), branch-free so that a loop over it
/// vectorises (libm's `logf` is one call per element): x = 2^e m with m in [√½, √2), ln m =
/// 2 atanh(s) with s = (m - 1) / (m + 1), |s| <= 0.172, by its series to s^9 (truncation
/// 4e-9 relative), plus e ln 2 with ln 2 split in two. Within 2 ulp of the exact value, and
/// relatively that accurate near x = 1 too (m - 1 is exact there). For x <= 0 or NaN the
/// result is meaningless (callers only use it for x > 0).
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Subnormals scaled into the normal range (exactly), their exponent corrected.
    let tiny = x < f32::MIN_POSITIVE;
    let x = if tiny { x * 16_777_216.0 } else { x };
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127 - if tiny { 24 } else { 0 };
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > std::f32::consts::SQRT_2;
    m = if big { m * 0.5 } else { m };
    e += big as i32;
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    let series = 1.0 + z * (1.0 / 3.0 + z * (1.0 / 5.0 + z * (1.0 / 7.0 + z * (1.0 / 9.0))));
    let ef = e as f32;
    (2.0 * s * series + ef * LN2_LO) + ef * LN2_HI
}

/// e^x in f32 for x in [-80, 80] (callers clamp), branch-free so that a loop over it
/// vectorises (libm's `expf` is one call per element, 7 % of a solve's time at 400 x 400):
/// x = n ln 2 + r with n = round(x / ln 2) (by the 1.5 · 2^23 shift, which also leaves n in
/// the low bits of the sum) and |r| <= ½ ln 2, ln 2 split in two so that n ln 2 is exact;
/// e^r by Cephes' `expf` polynomial, then scaled by 2^n built from its bits. Within 2 ulp of
/// the exact value over the whole range (unit-tested against f64 `exp`); the weights it
/// gives are stored in f32 anyway. No FMA is used, so every build gives the same bits.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const SHIFT: f32 = 12_582_912.0;
    // 355 / 512 exactly (9 bits), so n · LN2_HI is exact for |n| <= 2^15.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let t = x * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let y = p * (r * r) + r + 1.0;
    let ni = (t.to_bits() as i32).wrapping_sub(0x4b40_0000);
    y * f32::from_bits(((ni + 127) << 23) as u32)
}

/// `v[i] = exp_f32(v[i])` for every element (8 lanes with AVX2).
pub(super) fn exp_all(v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { exp_all_avx2(v) };
        return;
    }
    v.iter_mut().for_each(|x| *x = exp_f32(*x));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn exp_all_avx2(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = exp_f32(*x));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vectorisable `ln_f32` is within 2 ulp (f32) of the exact logarithm, from
    /// subnormals to 1e30, and relatively as accurate next to 1.
    #[test]
    fn ln_f32_is_within_two_ulp() {
        let mut worst = 0.0f64;
        let mut check = |x: f32| {
            let exact = (x as f64).ln();
            let got = ln_f32(x) as f64;
            let ulp = ((exact as f32).abs() as f64 * f32::EPSILON as f64).max(f64::MIN_POSITIVE);
            worst = worst.max((got - exact).abs() / ulp);
        };
        // Every 997th f32 bit pattern from the smallest subnormal to 1e30.
        let mut b = 1u32;
        while f32::from_bits(b) < 1e30 {
            check(f32::from_bits(b));
            b += 997;
        }
        for i in 1..100_000 {
            check(1.0 + i as f32 * 1e-7);
            check(1.0 - i as f32 * 1e-7);
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
    }

    /// The vectorisable `exp_f32` is within 2 ulp (f32) of the exact exponential over the
    /// callers' range [-80, 80] (every 61st f32 bit pattern, both signs) and exact at 0.
    #[test]
    fn exp_f32_is_within_two_ulp() {
        let mut worst = 0.0f64;
        let mut check = |x: f32| {
            let exact = (x as f64).exp();
            let got = exp_f32(x) as f64;
            let ulp = (exact as f32) as f64 * f32::EPSILON as f64;
            worst = worst.max((got - exact).abs() / ulp);
        };
        let mut b = 0u32;
        while f32::from_bits(b) <= 80.0 {
            check(f32::from_bits(b));
            check(-f32::from_bits(b));
            b += 61;
        }
        check(80.0);
        check(-80.0);
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(exp_f32(0.0), 1.0);
    }
}
