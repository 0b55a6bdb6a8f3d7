//! Offline tracking runs: the [`Controller`] against the simulated chair of `wheelchair-model`,
//! everything in one process on a virtual clock.
//!
//! The loop is the robot's, with the IPC taken out: the controller ticks at its rate and sends
//! wheel-speed set-points; two [`WheelSpeedPi`] loops (with the actuator's gains,
//! [`pi::loaded_gains`] for the motor carrying the chair's load) turn set-points and measured wheel
//! speeds into armature voltages every PI period; the [`Plant`] integrates the dynamics
//! (eq. 6.26-6.29) with the DC motors (eq. 8.5) by RK2. The controller sees what it sees on the
//! robot: odometry at its rate, integrated from the wheel angles, and a localizer pose at
//! 10 Hz that describes the chair `pose_latency_s` in the past (the true pose then; the
//! localizer's own error is not modelled here).
//!
//! The reference paths after the seed (ch. 13.1) are [`SeedPath::Line`] (constant heading),
//! [`SeedPath::Cosine`] and [`SeedPath::Exponential`]; a file of `x y` lines can be tracked too.
//! The chair starts at rest, heading along the path, with the point that follows it on the
//! path's start: the axle centre with `axle_on_path` (the default), else P_l. Either way P_l
//! ends on the goal.

use crate::config::ControllerConfig;
use crate::controller::{Controller, ControllerError, StopReason};
use crate::dead_reckoning::wrap_angle;
use serde::Serialize;
use shared_types::msg::{
    Header, Odometry, Path, PathStatus, PoseEstimate, PoseStatus, PATH_CAPACITY,
};
use std::collections::VecDeque;
use wheelchair_model::{pi, ChairParams, Plant, SlipParams, WheelSpeedPi};

/// The seed's reference paths (ch. 13.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedPath {
    /// Straight line of constant heading: y = 1 m for x in [0, 6] m.
    Line,
    /// y = 0.5 cos(2π x / 4) for x in [0, 8] m: two periods, tightest radius 0.81 m.
    Cosine,
    /// y = 1.5 (1 - e^(-x)) for x in [0, 6] m: a turn that straightens out.
    Exponential,
}

impl SeedPath {
    /// All three, for tests and reports.
    pub const ALL: [SeedPath; 3] = [SeedPath::Line, SeedPath::Cosine, SeedPath::Exponential];

    /// Parses `line`, `cosine` or `exponential`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "line" | "constant" => Some(Self::Line),
            "cosine" => Some(Self::Cosine),
            "exponential" => Some(Self::Exponential),
            _ => None,
        }
    }

    /// The name `from_name` accepts.
    pub fn name(self) -> &'static str {
        match self {
            Self::Line => "line",
            Self::Cosine => "cosine",
            Self::Exponential => "exponential",
        }
    }

    /// Waypoints every 2 cm of x.
    pub fn points(self) -> Vec<[f64; 2]> {
        let (x_end, f): (f64, fn(f64) -> f64) = match self {
            Self::Line => (6.0, |_| 1.0),
            Self::Cosine => (8.0, |x| 0.5 * (2.0 * std::f64::consts::PI * x / 4.0).cos()),
            Self::Exponential => (6.0, |x| 1.5 * (1.0 - (-x).exp())),
        };
        let n = (x_end / 0.02).round() as usize;
        (0..=n)
            .map(|k| {
                let x = x_end * k as f64 / n as f64;
                [x, f(x)]
            })
            .collect()
    }
}

/// Why a tracking run could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The controller refused its configuration.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// The chair model refused its parameters, or the PI design failed.
    #[error("chair model: {0}")]
    Model(#[from] wheelchair_model::ModelError),
    /// The path file could not be read or parsed.
    #[error("{0}")]
    PathFile(String),
    /// The path has fewer than two distinct points or more than a path message holds.
    #[error("path must have 2..={PATH_CAPACITY} points, has {0}")]
    PathSize(usize),
    /// The pose latency is negative or not a number.
    #[error("--pose-latency-ms {0}: must be >= 0")]
    PoseLatency(f64),
}

/// The points of the reference `name`: one of the seed's paths ([`SeedPath::from_name`]), else
/// a path file ([`read_path_file`]).
pub fn reference_points(name: &str) -> Result<Vec<[f64; 2]>, TrackError> {
    match SeedPath::from_name(name) {
        Some(p) => Ok(p.points()),
        None => read_path_file(std::path::Path::new(name)),
    }
}

impl TrackSettings {
    /// The default settings with localizer poses `latency_ms` old when they arrive (the
    /// `track --pose-latency-ms` option; must be finite and >= 0).
    pub fn with_pose_latency_ms(latency_ms: f64) -> Result<Self, TrackError> {
        if !(latency_ms.is_finite() && latency_ms >= 0.0) {
            return Err(TrackError::PoseLatency(latency_ms));
        }
        Ok(Self {
            pose_latency_s: latency_ms * 1e-3,
            ..Default::default()
        })
    }
}

/// Reads a path file: one `x y` (or `x,y`) pair in metres per line, `#` starts a comment.
pub fn read_path_file(path: &std::path::Path) -> Result<Vec<[f64; 2]>, TrackError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| TrackError::PathFile(format!("{}: {e}", path.display())))?;
    let mut pts = Vec::new();
    for (no, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let nums: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        let parse = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite());
        match nums.as_slice() {
            [x, y] => match (parse(x), parse(y)) {
                (Some(x), Some(y)) => pts.push([x, y]),
                _ => {
                    return Err(TrackError::PathFile(format!(
                        "{}:{}: expected two numbers, got {line:?}",
                        path.display(),
                        no + 1
                    )))
                }
            },
            _ => {
                return Err(TrackError::PathFile(format!(
                    "{}:{}: expected `x y`, got {line:?}",
                    path.display(),
                    no + 1
                )))
            }
        }
    }
    Ok(pts)
}

/// Settings of the simulated loop around the controller.
#[derive(Clone, Debug)]
pub struct TrackSettings {
    /// Period of the PI wheel-speed loops and of the plant's zero-order hold, s (default 2 ms,
    /// the seed design's sample period).
    pub pi_period_s: f64,
    /// Closed-loop double pole of the PI wheel-speed loops placed on the loaded wheel, rad/s
    /// (default 10, the actuator's default `loaded_bandwidth_rad_s`).
    pub pi_bandwidth_rad_s: f64,
    /// Age of each localizer pose when it reaches the controller, s (default 0.1: a scan
    /// period).
    pub pose_latency_s: f64,
    /// Longest simulated time, s (default: path length / 0.1 m/s + 30 s).
    pub timeout_s: Option<f64>,
    /// Start pose of the axle centre (x, y, θ); default: P_l on the start of the path,
    /// heading along it.
    pub start: Option<[f64; 3]>,
    /// Wheel slip of the simulated chair (default none): odometry then drifts and only the
    /// localizer's poses pull the estimate back.
    pub slip: SlipParams,
}

impl Default for TrackSettings {
    fn default() -> Self {
        Self {
            pi_period_s: 0.002,
            pi_bandwidth_rad_s: 10.0,
            pose_latency_s: 0.1,
            timeout_s: None,
            start: None,
            slip: SlipParams::default(),
        }
    }
}

/// Figures of one tracking run.
#[derive(Clone, Debug, Serialize)]
pub struct TrackReport {
    /// Mean of |y_ref - y|² of P_l over all control ticks, cm².
    pub mse_cm2: f64,
    /// Largest |y_ref - y|, m.
    pub max_error_m: f64,
    /// Largest true wheel speed magnitude, rad/s.
    pub max_wheel_speed_rad_s: f64,
    /// Simulated time until the goal was reached (or the timeout), s.
    pub duration_s: f64,
    /// True if the controller reported the goal reached.
    pub goal_reached: bool,
    /// Largest |θ - path direction| at the point nearest the axle, after the first 2 s, rad
    /// (the zero dynamics).
    pub max_heading_error_rad: f64,
    /// Largest distance of the true axle centre from the path after the first 2 s, m (how
    /// far it cuts the bends: P_l on the path puts it on the inside of every bend).
    pub max_axle_off_path_m: f64,
    /// RMS distance of the true axle centre from the path after the first 2 s, m.
    pub rms_axle_off_path_m: f64,
    /// |θ - path direction| at the end, rad.
    pub final_heading_error_rad: f64,
    /// Distance of the true P_l from the goal at the end, m.
    pub final_goal_distance_m: f64,
    /// Control ticks the figures cover.
    pub ticks: u64,
}

/// The options of the `track` subcommand (`wheelchair-controller track --help`).
#[derive(Clone, Debug, PartialEq, clap::Args)]
pub struct TrackArgs {
    /// `line`, `cosine`, `exponential` (the seed's paths, ch. 13.1) or a file of `x y` lines
    /// in metres.
    #[arg(long)]
    pub reference: String,
    /// Config file with a `[controller]` section (default: built-in defaults).
    #[arg(
        long,
        help = "Config file with a [controller] section (default: built-in defaults)"
    )]
    pub config: Option<std::path::PathBuf>,
    /// Age of each localizer pose when it reaches the controller, ms.
    #[arg(long, default_value_t = 100.0)]
    pub pose_latency_ms: f64,
    /// Print JSON: {"mse_cm2", "max_error_m", "max_wheel_speed_rad_s", "duration_s",
    /// "goal_reached", "max_heading_error_rad", "max_axle_off_path_m",
    /// "rms_axle_off_path_m", "final_heading_error_rad", ...}.
    #[arg(long)]
    pub json: bool,
    /// Track as the service does by default (`axle_on_path = true`: P_l follows the path
    /// moved d + L ahead, the axle centre the path) instead of the seed's formulation (P_l
    /// on the path), which the seed's figure of merit, the MSE of P_l, is defined for.
    /// `track` sets `axle_on_path` from this flag, whatever the config file says.
    #[arg(long)]
    pub axle_on_path: bool,
}

impl TrackArgs {
    /// The tracking run these options ask for, with `cfg` (the `--config` file's section, or
    /// the defaults) and its chair; `axle_on_path` is taken from the flag.
    pub fn run(&self, mut cfg: ControllerConfig) -> Result<TrackReport, TrackError> {
        cfg.axle_on_path = self.axle_on_path;
        let points = reference_points(&self.reference)?;
        let settings = TrackSettings::with_pose_latency_ms(self.pose_latency_ms)?;
        track(&points, &cfg, &cfg.chair, &settings)
    }
}

impl TrackReport {
    /// The one-line text report of `track` for the reference named `reference`.
    pub fn summary(&self, reference: &str) -> String {
        format!(
            "{reference}: MSE {:.3} cm^2, max error {:.3} m (P_l), axle off the path {:.3} m RMS, \
             {:.3} m max, max wheel speed {:.2} rad/s, {:.1} s, goal {}",
            self.mse_cm2,
            self.max_error_m,
            self.rms_axle_off_path_m,
            self.max_axle_off_path_m,
            self.max_wheel_speed_rad_s,
            self.duration_s,
            if self.goal_reached {
                "reached"
            } else {
                "NOT reached"
            }
        )
    }
}

/// Runs the controller along `points` against the model chair `chair`.
pub fn track(
    points: &[[f64; 2]],
    cfg: &ControllerConfig,
    chair: &ChairParams,
    settings: &TrackSettings,
) -> Result<TrackReport, TrackError> {
    if points.len() < 2 || points.len() > PATH_CAPACITY {
        return Err(TrackError::PathSize(points.len()));
    }
    let cfg = cfg.clone();
    let mut ctl = Controller::new(cfg.clone(), *chair)?;
    // No laser in this loop: every tick sees an empty room (every beam without a return), so
    // the scan check stays on and never stops the run.
    let mut clear: shared_types::LaserScan = bytemuck::Zeroable::zeroed();
    clear.count = 181;
    clear.angle_min = -std::f32::consts::FRAC_PI_2;
    clear.angle_increment = std::f32::consts::PI / 180.0;
    clear.range_min_m = 0.02;
    clear.range_max_m = 5.6;
    clear.ranges_mm[..181].fill(5600);
    let offset = ctl.linearization().offset_m;

    // The geometry of the path, for the heading check (same curve as the controller's).
    let curve =
        crate::curve::Curve::from_points(points, cfg.path_resample_m, cfg.path_smoothing_passes)
            .map_err(|e| TrackError::PathFile(e.to_string()))?;
    let start = curve.at(0.0);
    let th0 = start.t[1].atan2(start.t[0]);

    // The point of the chair that follows the path: the axle centre with `axle_on_path`,
    // else P_l (d + L ahead of it). It starts on the path's first point, facing along it.
    let ahead = if cfg.axle_on_path { 0.0 } else { offset };
    let mut plant = Plant::new(*chair, settings.slip, 1)?;
    let [x0, y0, th0] = settings.start.unwrap_or([
        start.p[0] - ahead * th0.cos(),
        start.p[1] - ahead * th0.sin(),
        th0,
    ]);
    plant.set_pose(x0, y0, th0);
    let g = pi::loaded_gains(chair, settings.pi_bandwidth_rad_s)?;
    let limit = pi::DesignSpec::SEED.voltage_limit;
    let mut pis =
        [0, 1].map(|_| WheelSpeedPi::with_gains(g.kp, g.ti_s, settings.pi_period_s, limit));

    let mut path: Box<Path> = bytemuck::zeroed_box();
    path.status = PathStatus::Ok as u8;
    path.goal_id = 1;
    path.count = points.len() as u32;
    path.points[..points.len()].copy_from_slice(points);
    let goal = *points.last().unwrap();
    path.goal_x = goal[0];
    path.goal_y = goal[1];
    ctl.on_path(&path);

    let ns = |s: f64| (s * 1e9).round() as u64;
    let pi_ns = ns(settings.pi_period_s);
    let ctl_ns = ns(1.0 / cfg.rate_hz);
    let pose_ns = ns(0.1);
    let latency_ns = ns(settings.pose_latency_s);
    let timeout = settings.timeout_s.unwrap_or(curve.length() / 0.1 + 30.0);
    let end_ns = ns(timeout);

    // Odometry: integrated from the wheel angles in an odom frame starting at the origin.
    let (r, b) = (chair.wheel_radius_m, chair.half_axle_width_m);
    let mut odom = [0.0f64; 3];
    let mut last_angles = plant.wheel_angles();
    let mut pending: VecDeque<(u64, [f64; 3])> = VecDeque::new();
    let mut seq = 0u64;

    let mut setpoint = [0.0; 2];
    let mut sum_e2 = 0.0;
    let mut max_e: f64 = 0.0;
    let mut max_w: f64 = 0.0;
    let mut max_heading: f64 = 0.0;
    let mut max_axle: f64 = 0.0;
    let (mut sum_axle2, mut axle_ticks) = (0.0, 0u64);
    let mut ticks = 0u64;
    let mut reached = false;
    let mut t = 0u64;
    let (mut next_pose, mut next_ctl) = (0u64, 0u64);
    while t <= end_ns {
        if t >= next_pose {
            next_pose += pose_ns;
            pending.push_back((t, [plant.x(), plant.y(), plant.theta()]));
        }
        while pending.front().is_some_and(|&(m, _)| m + latency_ns <= t) {
            let (m, q) = pending.pop_front().unwrap();
            seq += 1;
            let pose = PoseEstimate {
                header: Header {
                    seq,
                    stamp_ns: m,
                    sent_ns: t,
                    origin_stamp_ns: m,
                    origin_seq: seq,
                },
                x: q[0],
                y: q[1],
                theta: q[2],
                status: PoseStatus::Tracking as u8,
                ..Default::default()
            };
            ctl.on_pose(&pose);
        }
        if t >= next_ctl {
            next_ctl += ctl_ns;
            let a = plant.wheel_angles();
            let dl = (a[0] - last_angles[0]) * r;
            let dr = (a[1] - last_angles[1]) * r;
            last_angles = a;
            let ds = 0.5 * (dl + dr);
            let dth = (dr - dl) / (2.0 * b);
            let mid = odom[2] + 0.5 * dth;
            odom = [
                odom[0] + ds * mid.cos(),
                odom[1] + ds * mid.sin(),
                odom[2] + dth,
            ];
            ctl.on_odometry(&Odometry {
                header: Header {
                    stamp_ns: t,
                    ..Default::default()
                },
                x: odom[0],
                y: odom[1],
                theta: odom[2],
                ..Default::default()
            });
            clear.header.stamp_ns = t;
            ctl.on_scan(&clear);
            let cmd = ctl.tick(t);
            if cmd.reason == Some(StopReason::GoalReached) {
                reached = true;
                break;
            }
            setpoint = if cmd.stop { [0.0; 2] } else { cmd.omega };
            if let Some((y_ref, _)) = ctl.reference_point() {
                let y = [
                    plant.x() + offset * plant.theta().cos(),
                    plant.y() + offset * plant.theta().sin(),
                ];
                let e2 = (y_ref[0] - y[0]).powi(2) + (y_ref[1] - y[1]).powi(2);
                sum_e2 += e2;
                max_e = max_e.max(e2.sqrt());
                ticks += 1;
            }
            if t >= ns(2.0) {
                let (heading, off) = axle_against_path(&curve, &plant);
                max_heading = max_heading.max(heading);
                max_axle = max_axle.max(off);
                sum_axle2 += off * off;
                axle_ticks += 1;
            }
        }
        let w = plant.wheel_speeds();
        max_w = max_w.max(w[0].abs()).max(w[1].abs());
        let volts = [
            pis[0].step(setpoint[0], w[0]),
            pis[1].step(setpoint[1], w[1]),
        ];
        plant.step(settings.pi_period_s, volts);
        t += pi_ns;
    }
    let y = [
        plant.x() + offset * plant.theta().cos(),
        plant.y() + offset * plant.theta().sin(),
    ];
    Ok(TrackReport {
        mse_cm2: if ticks > 0 {
            sum_e2 / ticks as f64 * 1e4
        } else {
            0.0
        },
        max_error_m: max_e,
        max_wheel_speed_rad_s: max_w,
        duration_s: t as f64 * 1e-9,
        goal_reached: reached,
        max_heading_error_rad: max_heading,
        max_axle_off_path_m: max_axle,
        rms_axle_off_path_m: (sum_axle2 / axle_ticks.max(1) as f64).sqrt(),
        final_heading_error_rad: axle_against_path(&curve, &plant).0,
        final_goal_distance_m: (goal[0] - y[0]).hypot(goal[1] - y[1]),
        ticks,
    })
}

/// |θ - direction of the path| at the point of the path nearest the axle centre, rad, and the
/// axle's distance from that point, m.
fn axle_against_path(curve: &crate::curve::Curve, plant: &Plant) -> (f64, f64) {
    let axle = [plant.x(), plant.y()];
    let c = curve.at(curve.project(axle, 0.0, f64::INFINITY));
    (
        wrap_angle(plant.theta() - c.t[1].atan2(c.t[0])).abs(),
        (c.p[0] - axle[0]).hypot(c.p[1] - axle[1]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn references_by_seed_name_or_file() {
        assert_eq!(
            reference_points("cosine").unwrap(),
            SeedPath::Cosine.points()
        );
        let mut f = temp_file("ref.txt");
        std::io::Write::write_all(&mut f.1, b"0 0\n1 0.5\n").unwrap();
        let name = f.0.display().to_string();
        assert_eq!(
            reference_points(&name).unwrap(),
            vec![[0.0, 0.0], [1.0, 0.5]]
        );
        assert!(matches!(
            reference_points("no-such-path.txt"),
            Err(TrackError::PathFile(_))
        ));
    }

    /// A new file `name` in a directory of this test process under the system's temp dir.
    fn temp_file(name: &str) -> (std::path::PathBuf, std::fs::File) {
        let dir = std::env::temp_dir().join(format!("wheelchair-track-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        let f = std::fs::File::create(&p).unwrap();
        (p, f)
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        track: TrackArgs,
    }

    #[test]
    fn the_track_options_default_to_the_seed_formulation_and_100_ms() {
        use clap::Parser;
        let a = Cli::parse_from(["track", "--reference", "line"]).track;
        assert_eq!(a.reference, "line");
        assert_eq!(
            (a.pose_latency_ms, a.json, a.axle_on_path),
            (100.0, false, false)
        );
        assert_eq!(a.config, None);
        // The flag, not the config, decides `axle_on_path`.
        let cfg = ControllerConfig {
            axle_on_path: true,
            ..Default::default()
        };
        let bad = TrackArgs {
            reference: "no-such-path.txt".into(),
            ..a.clone()
        };
        assert!(matches!(bad.run(cfg.clone()), Err(TrackError::PathFile(_))));
        let late = TrackArgs {
            pose_latency_ms: -5.0,
            ..a
        };
        assert!(matches!(late.run(cfg), Err(TrackError::PoseLatency(_))));
    }

    #[test]
    fn the_pose_latency_must_be_a_non_negative_number() {
        let s = TrackSettings::with_pose_latency_ms(100.0).unwrap();
        assert!((s.pose_latency_s - 0.1).abs() < 1e-12);
        assert_eq!(s.pi_period_s, TrackSettings::default().pi_period_s);
        assert_eq!(
            TrackSettings::with_pose_latency_ms(0.0)
                .unwrap()
                .pose_latency_s,
            0.0
        );
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = TrackSettings::with_pose_latency_ms(bad).unwrap_err();
            assert!(e.to_string().starts_with("--pose-latency-ms"), "{e}");
        }
    }

    #[test]
    fn the_text_report_names_the_reference_and_the_goal() {
        let r = TrackReport {
            mse_cm2: 0.69079,
            max_error_m: 0.0399,
            max_wheel_speed_rad_s: 3.928,
            duration_s: 20.42,
            goal_reached: true,
            max_heading_error_rad: 0.05,
            max_axle_off_path_m: 0.039,
            rms_axle_off_path_m: 0.022,
            final_heading_error_rad: 0.0,
            final_goal_distance_m: 0.0,
            ticks: 1021,
        };
        assert_eq!(
            r.summary("cosine"),
            "cosine: MSE 0.691 cm^2, max error 0.040 m (P_l), axle off the path 0.022 m RMS, \
             0.039 m max, max wheel speed 3.93 rad/s, 20.4 s, goal reached"
        );
        let missed = TrackReport {
            goal_reached: false,
            ..r
        };
        assert!(missed.summary("line").ends_with("goal NOT reached"));
    }

    /// The seed's formulation: P_l itself on the path (y_ref on it, eq. 7.25-7.26).
    fn seed_config() -> ControllerConfig {
        ControllerConfig {
            axle_on_path: false,
            ..Default::default()
        }
    }

    fn run_with(p: SeedPath, cfg: &ControllerConfig) -> TrackReport {
        let r = track(
            &p.points(),
            cfg,
            &ChairParams::default(),
            &TrackSettings::default(),
        )
        .unwrap();
        eprintln!(
            "{} (axle_on_path {}): {}",
            p.name(),
            cfg.axle_on_path,
            serde_json::to_string(&r).unwrap()
        );
        r
    }

    fn run(p: SeedPath) -> TrackReport {
        run_with(p, &seed_config())
    }

    /// The seed's figure of merit (ch. 13.1, 14): MSE of P_l with dynamics and PI loops in the
    /// loop, P_l on the path as in the seed. The seed reports 6 cm²; the issue asks for at most
    /// 2 cm² on each path.
    #[test]
    fn seed_paths_are_tracked_within_2_cm2() {
        for p in SeedPath::ALL {
            let r = run(p);
            assert!(r.goal_reached, "{}: goal not reached", p.name());
            assert!(r.mse_cm2 <= 2.0, "{}: MSE {} cm^2", p.name(), r.mse_cm2);
            // Arrival within the goal tolerance (0.10 m).
            assert!(
                r.final_goal_distance_m <= 0.10,
                "{}: {}",
                p.name(),
                r.final_goal_distance_m
            );
            // Never faster than the configured wheel limit (4.5 rad/s) by more than the PI's
            // transient overshoot.
            assert!(
                r.max_wheel_speed_rad_s <= 4.5 * 1.05,
                "{}: {}",
                p.name(),
                r.max_wheel_speed_rad_s
            );
        }
    }

    /// With `axle_on_path` (the default) P_l tracks the path moved d + L ahead along its
    /// tangent (back onto the path over the last 0.54 m, so P_l ends on the goal) and the axle
    /// centre runs on the path itself: on the bending seed paths its RMS
    /// distance from the path is well under the seed formulation's, where the axle trails P_l
    /// on the inside of every bend (cosine 2.2 cm -> 0.8 cm, exponential 0.6 -> 0.3 cm at
    /// the time of writing), its largest distance no larger, and P_l ends on the goal.
    #[test]
    fn with_axle_on_path_the_axle_follows_the_seed_paths_closer() {
        for p in [SeedPath::Cosine, SeedPath::Exponential] {
            let seed = run(p);
            let axle = run_with(p, &ControllerConfig::default());
            assert!(axle.goal_reached, "{}: goal not reached", p.name());
            assert!(
                axle.rms_axle_off_path_m < 0.7 * seed.rms_axle_off_path_m,
                "{}: axle RMS {} m vs {} m with P_l on the path",
                p.name(),
                axle.rms_axle_off_path_m,
                seed.rms_axle_off_path_m
            );
            assert!(
                axle.max_axle_off_path_m <= seed.max_axle_off_path_m,
                "{}: {} vs {}",
                p.name(),
                axle.max_axle_off_path_m,
                seed.max_axle_off_path_m
            );
            assert!(axle.final_goal_distance_m <= 0.10, "{axle:?}");
            assert!(axle.max_wheel_speed_rad_s <= 4.5 * 1.05, "{axle:?}");
        }
    }

    /// Zero dynamics (the heading, not an output of eq. 7.22) stay bounded: after the start
    /// the chair's heading stays within 0.3 rad (17°) of the path direction on every path and
    /// ends within 0.1 rad of it, in both formulations. A diverging internal dynamics would
    /// show as the chair turning round (errors towards π).
    #[test]
    fn zero_dynamics_stay_bounded() {
        for (p, cfg) in SeedPath::ALL
            .into_iter()
            .flat_map(|p| [(p, seed_config()), (p, ControllerConfig::default())])
        {
            let r = run_with(p, &cfg);
            assert!(
                r.max_heading_error_rad < 0.3,
                "{}: {}",
                p.name(),
                r.max_heading_error_rad
            );
            assert!(
                r.final_heading_error_rad < 0.1,
                "{}: {}",
                p.name(),
                r.final_heading_error_rad
            );
        }
    }

    #[test]
    fn a_goal_behind_the_chair_is_reached() {
        // The planner's path starts at the axle and leads backwards: the chair must turn
        // round (P_l swings about the axle) before it can follow.
        let pts: Vec<[f64; 2]> = (0..=100)
            .map(|k| [-3.0 * k as f64 / 100.0, 0.5 * k as f64 / 100.0])
            .collect();
        let settings = TrackSettings {
            start: Some([0.0, 0.0, 0.0]),
            ..Default::default()
        };
        let r = track(
            &pts,
            &ControllerConfig::default(),
            &ChairParams::default(),
            &settings,
        )
        .unwrap();
        eprintln!("behind: {}", serde_json::to_string(&r).unwrap());
        assert!(r.goal_reached, "{r:?}");
        assert!(r.final_heading_error_rad < 0.1, "{r:?}");
        assert!(r.max_wheel_speed_rad_s <= 4.5 * 1.05, "{r:?}");
    }

    #[test]
    fn slipping_wheels_are_corrected_by_the_localizer_poses() {
        // Slip of 0.5 % mean and 1 % std per wheel (2 s correlation; an indoor floor) makes
        // the chair move differently from its wheels, so odometry drifts and only the poses
        // (10 Hz, 100 ms late) show it. The outer law has no integral action: a velocity
        // disturbance w leaves a steady error (1/|p1| + 1/|p2|) w = 0.73 w, so slip costs
        // accuracy (0.69 -> 1.2 cm^2 here; 2 % std costs about 2.4 cm^2).
        let settings = TrackSettings {
            slip: SlipParams {
                mean: 0.005,
                std: 0.01,
                correlation_time_s: 2.0,
            },
            ..Default::default()
        };
        let r = track(
            &SeedPath::Cosine.points(),
            &seed_config(),
            &ChairParams::default(),
            &settings,
        )
        .unwrap();
        eprintln!("slip: {}", serde_json::to_string(&r).unwrap());
        assert!(r.goal_reached && r.mse_cm2 <= 2.0, "{r:?}");
    }

    #[test]
    fn path_files_parse_and_bad_lines_are_named() {
        let dir = std::env::temp_dir().join(format!("ctl-track-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.txt");
        std::fs::write(&good, "# x y\n0 0\n1.5,0.5\n\n2 1 # end\n").unwrap();
        assert_eq!(
            read_path_file(&good).unwrap(),
            vec![[0.0, 0.0], [1.5, 0.5], [2.0, 1.0]]
        );
        let bad = dir.join("bad.txt");
        std::fs::write(&bad, "0 0\n1 x\n").unwrap();
        let e = read_path_file(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.txt:2"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
