//! Time parameterization of a [`Curve`]: the reference y_ref(t), ẏ_ref(t), ÿ_ref(t) for the
//! point P_l.
//!
//! A speed limit v_lim(s) is computed once per path: the maximum speed, in curves the lower of
//! sqrt(a_lat / |κ|) (comfortable centripetal acceleration) and ω_max / |κ| (yaw rate), and a
//! backward pass so every limit can be met with the configured deceleration, ending at rest on
//! the goal. The progress (s, v) along the curve is then integrated on line, one control step
//! at a time, accelerating at most at a_max towards v_lim(s). Integrating on line (instead of
//! a fixed table t -> s) lets the reference keep its speed when a replanned path replaces the
//! current one, pause while a safety stop holds the chair, and wait while the chair lags.

use crate::config::ControllerConfig;
use crate::curve::Curve;
use shared_types::masks::SpeedMask;

/// Spacing of the speed profile's samples on a path through speed zones, m.
const ZONE_STEP_M: f64 = 0.05;

/// Speed limits along a curve, sampled at its knots.
#[derive(Clone, Debug)]
pub struct SpeedProfile {
    s: Vec<f64>,
    v: Vec<f64>,
    creep: f64,
}

impl SpeedProfile {
    /// The limit v_lim(s) for `curve` under the limits in `cfg`.
    pub fn new(curve: &Curve, cfg: &ControllerConfig) -> Self {
        Self::with_zones(curve, cfg, None)
    }

    /// [`SpeedProfile::new`] also under the speed zones of `zones`: `(mask, reach_m)` caps
    /// v_lim(s) at the lowest zone limit within `reach_m` of the curve from `s - reach_m` to `s`
    /// (the curve is P_l's; the body trails it by about `reach_m` and cuts inside bends, so the
    /// limit holds wherever the body may be in the zone). The backward pass then brakes into
    /// each zone.
    pub fn with_zones(
        curve: &Curve,
        cfg: &ControllerConfig,
        zones: Option<(&SpeedMask, f64)>,
    ) -> Self {
        // Zones are sampled every ZONE_STEP_M along the curve (the curve's own knots may be
        // far apart on a straight), so no zone edge falls between two samples.
        let (s, kappa) = match zones {
            None => (curve.knots().to_vec(), curve.curvature_samples()),
            Some(_) => {
                let len = curve.length();
                let n = (len / ZONE_STEP_M).ceil().max(1.0) as usize;
                let s: Vec<f64> = (0..=n).map(|k| (k as f64 * ZONE_STEP_M).min(len)).collect();
                let kappa = s.iter().map(|&si| curve.at(si).kappa).collect();
                (s, kappa)
            }
        };
        let mut v: Vec<f64> = kappa
            .iter()
            .map(|k| {
                let k = k.abs().max(1e-9);
                cfg.max_speed_m_s
                    .min((cfg.max_lateral_accel_m_s2 / k).sqrt())
                    .min(cfg.max_yaw_rate_rad_s / k)
            })
            .collect();
        if let Some((mask, reach)) = zones {
            let top = cfg.max_speed_m_s;
            let zone: Vec<f64> = s
                .iter()
                .map(|&si| {
                    // The body is not on P_l's curve (the axle cuts inside a bend): the lowest
                    // limit on a ring of radius `reach` round the point counts too.
                    let p = curve.at(si).p;
                    (0..=8)
                        .map(|k| {
                            let (r, a) = if k == 0 {
                                (0.0, 0.0)
                            } else {
                                (reach, k as f64 * std::f64::consts::FRAC_PI_4)
                            };
                            let q = [p[0] + r * a.cos(), p[1] + r * a.sin()];
                            mask.limit_at(q[0], q[1], top).unwrap_or(top)
                        })
                        .fold(top, f64::min)
                })
                .collect();
            // The lowest zone limit over the trailing window [s_i - reach, s_i], widened by
            // one sample so that the limit interpolated between samples holds to its end too.
            let mut lo = 0;
            for i in 0..v.len() {
                while s[i] - s[lo] > reach + ZONE_STEP_M {
                    lo += 1;
                }
                let cap = zone[lo..=i].iter().copied().fold(top, f64::min);
                v[i] = v[i].min(cap);
            }
        }
        if let Some(last) = v.last_mut() {
            *last = 0.0;
        }
        // Backward pass: v_i^2 <= v_{i+1}^2 + 2 a_dec ds, so each limit is reachable braking.
        for i in (0..v.len().saturating_sub(1)).rev() {
            let ds = s[i + 1] - s[i];
            v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * cfg.max_decel_m_s2 * ds).sqrt());
        }
        Self {
            s,
            v,
            creep: cfg.creep_speed_m_s,
        }
    }

    /// v_lim at arc length `s`, linearly interpolated, never below the creep speed before the
    /// end (so the reference arrives in finite time) and zero at the end.
    pub fn limit(&self, s: f64) -> f64 {
        let end = *self.s.last().unwrap_or(&0.0);
        if s >= end {
            return 0.0;
        }
        let i = match self.s.binary_search_by(|k| k.total_cmp(&s)) {
            Ok(i) => i,
            Err(i) => i.saturating_sub(1),
        };
        let i = i.min(self.s.len().saturating_sub(2));
        let h = self.s[i + 1] - self.s[i];
        let t = if h > 0.0 {
            ((s - self.s[i]) / h).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (self.v[i] + t * (self.v[i + 1] - self.v[i])).max(self.creep)
    }
}

/// Reference of P_l at one instant (eq. 7.25-7.26 inputs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSample {
    /// y_ref, m.
    pub y: [f64; 2],
    /// ẏ_ref, m/s.
    pub dy: [f64; 2],
    /// ÿ_ref, m/s^2.
    pub ddy: [f64; 2],
    /// Arc length of the reference on the curve, m.
    pub s: f64,
    /// Speed of the reference along the curve, m/s.
    pub v: f64,
}

/// The on-line progress (s, v) of the reference along one curve.
#[derive(Clone, Debug)]
pub struct Reference {
    curve: Curve,
    profile: SpeedProfile,
    s: f64,
    v: f64,
    a: f64,
    max_accel: f64,
    max_decel: f64,
    max_lateral: f64,
}

impl Reference {
    /// A reference on `curve` starting at arc length `s0` with speed `v0` (clamped to the
    /// profile there).
    pub fn new(curve: Curve, cfg: &ControllerConfig, s0: f64, v0: f64) -> Self {
        Self::with_zones(curve, cfg, s0, v0, None)
    }

    /// [`Reference::new`] under speed zones ([`SpeedProfile::with_zones`]).
    pub fn with_zones(
        curve: Curve,
        cfg: &ControllerConfig,
        s0: f64,
        v0: f64,
        zones: Option<(&SpeedMask, f64)>,
    ) -> Self {
        let profile = SpeedProfile::with_zones(&curve, cfg, zones);
        let s = s0.clamp(0.0, curve.length());
        let v = v0.clamp(0.0, profile.limit(s));
        Self {
            curve,
            profile,
            s,
            v,
            a: 0.0,
            max_accel: cfg.max_accel_m_s2,
            max_decel: cfg.max_decel_m_s2,
            max_lateral: cfg.max_lateral_accel_m_s2,
        }
    }

    /// The curve being followed.
    pub fn curve(&self) -> &Curve {
        &self.curve
    }

    /// Current arc length, m.
    pub fn s(&self) -> f64 {
        self.s
    }

    /// Current speed along the curve, m/s.
    pub fn speed(&self) -> f64 {
        self.v
    }

    /// True once the reference has come to rest at the end of the curve.
    pub fn finished(&self) -> bool {
        self.s >= self.curve.length() && self.v == 0.0
    }

    /// Restarts from rest at arc length `s` (after a safety stop: the chair stood still).
    pub fn restart_at(&mut self, s: f64) {
        self.s = s.clamp(0.0, self.curve.length());
        self.v = 0.0;
        self.a = 0.0;
    }

    /// Advances by `dt` seconds. With `hold` the reference brakes towards rest at the
    /// configured deceleration instead of following the profile (the chair lags behind).
    pub fn advance(&mut self, dt: f64, hold: bool) {
        if dt <= 0.0 {
            return;
        }
        let v0 = self.v;
        let v1 = if hold {
            (v0 - self.max_decel * dt).max(0.0)
        } else {
            let ahead = self.s + v0 * dt;
            // Friction-ellipse style: the closer the centripetal acceleration is to its limit,
            // the less tangential acceleration is asked for, so the outer wheel's motor is not
            // driven into its voltage limit accelerating through a bend.
            let lateral = v0 * v0 * self.curve.at(self.s).kappa.abs() / self.max_lateral;
            let accel = self.max_accel * (1.0 - lateral.min(1.0).powi(2)).sqrt();
            (v0 + accel * dt).min(self.profile.limit(ahead))
        };
        let mut s1 = self.s + 0.5 * (v0 + v1) * dt;
        let mut v1 = v1;
        let end = self.curve.length();
        if s1 >= end {
            s1 = end;
            v1 = 0.0;
        }
        self.a = (v1 - v0) / dt;
        self.s = s1;
        self.v = v1;
    }

    /// y_ref, ẏ_ref = v T, ÿ_ref = a T + v² κ N at the current progress.
    pub fn sample(&self) -> ReferenceSample {
        let c = self.curve.at(self.s);
        let n = [-c.t[1], c.t[0]];
        let vv = self.v * self.v * c.kappa;
        ReferenceSample {
            y: c.p,
            dy: [self.v * c.t[0], self.v * c.t[1]],
            ddy: [self.a * c.t[0] + vv * n[0], self.a * c.t[1] + vv * n[1]],
            s: self.s,
            v: self.v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(len: f64) -> Curve {
        Curve::from_points(&[[0.0, 0.0], [len, 0.0]], 0.05, 0).unwrap()
    }

    #[test]
    fn a_long_line_is_a_trapezoid_within_the_limits() {
        let cfg = ControllerConfig::default();
        let mut r = Reference::new(line(5.0), &cfg, 0.0, 0.0);
        let dt = 0.02;
        let mut t = 0.0;
        let mut vmax: f64 = 0.0;
        let mut prev_v = 0.0;
        while !r.finished() && t < 60.0 {
            r.advance(dt, false);
            t += dt;
            vmax = vmax.max(r.speed());
            let a = (r.speed() - prev_v) / dt;
            assert!(a <= cfg.max_accel_m_s2 + 1e-9, "accel {a} at t={t}");
            prev_v = r.speed();
        }
        assert!(r.finished(), "did not arrive");
        assert!((vmax - 0.5).abs() < 1e-9, "{vmax}");
        // Trapezoid: 5 m at 0.5 m/s plus 0.5/0.3 s lost in each ramp: 10 + 1.67 = 11.67 s,
        // plus the creep at the very end (a few tenths of a second).
        assert!(t > 11.5 && t < 12.5, "took {t} s");
        assert_eq!(r.sample().y, [5.0, 0.0]);
    }

    #[test]
    fn curves_are_taken_slower() {
        let cfg = ControllerConfig::default();
        // Radius 0.5 m: sqrt(0.25 * 0.5) = 0.354 m/s by lateral acceleration.
        let pts: Vec<[f64; 2]> = (0..=400)
            .map(|k| {
                let a = k as f64 / 400.0 * std::f64::consts::PI;
                [0.5 * a.sin(), 0.5 - 0.5 * a.cos()]
            })
            .collect();
        let mut all = vec![[-3.0, 0.0]];
        all.extend(pts);
        let c = Curve::from_points(&all, 0.05, 0).unwrap();
        let p = SpeedProfile::new(&c, &cfg);
        let mid = 3.0 + 0.25 * std::f64::consts::PI;
        let v = p.limit(mid);
        assert!((v - (0.25f64 * 0.5).sqrt()).abs() < 0.02, "{v}");
        assert!((p.limit(1.0) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn hold_brakes_to_rest_and_feedforward_matches_motion() {
        let cfg = ControllerConfig::default();
        let mut r = Reference::new(line(5.0), &cfg, 1.0, 0.5);
        r.advance(0.02, false);
        assert!((r.speed() - 0.5).abs() < 1e-9);
        for _ in 0..100 {
            r.advance(0.02, true);
        }
        assert_eq!(r.speed(), 0.0);
        let s = r.sample();
        assert_eq!(s.dy, [0.0, 0.0]);
    }

    #[test]
    fn a_speed_zone_is_braked_into_and_held_until_the_body_has_left_it() {
        use shared_types::map::GridMap;
        use shared_types::masks::SpeedUnit;
        use shared_types::msg::cell_from_probability;
        let cfg = ControllerConfig::default();
        // A mask over x 0..10 m, y -1..1 m at 0.1 m: value 50 (50 % of 0.5 m/s) for x in [4, 6).
        let mut m = GridMap::unknown(100, 20, 0.1, 0.0, -1.0);
        for j in 0..20 {
            for i in 0..100 {
                let k = m.index(i, j);
                let v = if (40..60).contains(&i) { 0.5 } else { 0.0 };
                m.cells[k] = cell_from_probability(v);
            }
        }
        let mask = SpeedMask::new(m, 100.0, -1.0, SpeedUnit::Percent);
        let reach = 0.4;
        let c = line(9.0);
        let p = SpeedProfile::with_zones(&c, &cfg, Some((&mask, reach)));
        let free = SpeedProfile::new(&c, &cfg);
        // Inside the zone, and until P_l is `reach` past its end: 0.25 m/s at most.
        for s in [4.0, 5.0, 5.95, 6.0 + reach - 0.06] {
            assert!(p.limit(s) <= 0.25 + 1e-9, "{} at s = {s}", p.limit(s));
        }
        // Braked into: slower than the free profile just before, reachable at max_decel.
        let before = 3.9;
        assert!(p.limit(before) < free.limit(before));
        let v_needed = (0.25f64.powi(2) + 2.0 * cfg.max_decel_m_s2 * (4.0 - before)).sqrt();
        assert!(p.limit(before) <= v_needed + 0.02, "{}", p.limit(before));
        // Beyond it, and far before it, the free limits.
        assert!((p.limit(7.5) - free.limit(7.5)).abs() < 1e-9);
        assert!((p.limit(1.0) - free.limit(1.0)).abs() < 1e-9);
    }
}
